from dataclasses import dataclass, field

import pytest

from md_bench.config import apply_overrides, diff, flatten, from_dict, to_dict
from md_bench.errors import UserError


@dataclass(frozen=True)
class Inner:
    units: int = 64
    lr: float = 1e-4
    act: str = "silu"
    norm: bool = True
    layers: tuple[int, ...] = (1, 2)


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    inner: Inner = field(default_factory=Inner)
    maybe: int | None = None


def test_overrides_parse_by_declared_type():
    cfg = apply_overrides(
        Outer(),
        [
            "inner.units=128",
            "inner.lr=3e-5",
            "inner.norm=false",
            "inner.layers=4,5,6",
            "name=abc",
            "maybe=7",
            "inner.units=1e3",
        ],
    )
    assert cfg.inner == Inner(units=1000, lr=3e-5, act="silu", norm=False, layers=(4, 5, 6))
    assert cfg.name == "abc" and cfg.maybe == 7
    assert apply_overrides(cfg, ["maybe=none"]).maybe is None
    assert Outer().inner.units == 64  # the original is untouched


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("inner.unitz=3", "unknown config key 'inner.unitz'; allowed at this level: inner.units"),
        ("inner.units=abc", "config key 'inner.units' takes an integer, got 'abc'"),
        ("inner.units=1.5", "takes an integer"),
        ("inner.norm=maybe", "takes true or false"),
        ("inner=3", "is a section"),
        ("name.x=3", "is a value, not a section"),
        ("noequals", "not of the form key=value"),
    ],
)
def test_bad_overrides_are_one_line_user_errors(override, fragment):
    with pytest.raises(UserError) as info:
        apply_overrides(Outer(), [override])
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_dict_round_trip_and_flatten():
    cfg = apply_overrides(Outer(), ["inner.layers=9"])
    data = to_dict(cfg)
    assert from_dict(Outer, data) == cfg
    assert flatten(cfg) == flatten(data)
    assert flatten(cfg)["inner.layers"] == [9]
    assert diff(flatten(cfg), flatten(Outer())) == [("inner.layers", [9], [1, 2])]
    with pytest.raises(UserError, match="unknown config key 'inner.bogus'"):
        from_dict(Outer, {"inner": {"bogus": 1}})
