from symascent.cli.main import main

raise SystemExit(main())
