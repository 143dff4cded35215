"""A flight plan's lazily built maps: membership, iteration and merging build nothing; the first lookup
builds once; unknown names raise KeyError as a dict does."""
import pytest

from symascent.closedloop.flightplan import LazyMaps


def test_lazy_maps_build_on_first_lookup_only():
    built = []

    def builder(name):
        def build():
            built.append(name)
            return f"fn_{name}"
        return build

    m = LazyMaps({"a": "fn_a"}, {"b": builder("b"), "c": builder("c")})
    assert "b" in m and "z" not in m and sorted(m) == ["a", "b", "c"] and len(m) == 3
    m2 = m.merged({"c": "fn_c2", "d": "fn_d"})
    assert built == []
    assert m["b"] == "fn_b" and m["b"] == "fn_b" and built == ["b"]
    assert m2["c"] == "fn_c2" and m2["b"] == "fn_b" and built == ["b"]      # m2 shares what m built
    assert m.get("c") == "fn_c" and built == ["b", "c"] and m2["c"] == "fn_c2"
    with pytest.raises(KeyError):
        m["z"]
