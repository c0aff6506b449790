import json
from dataclasses import dataclass

import pytest

from semanticflow_core.config import Config, field_choices, field_help, field_specs, param
from semanticflow_core.errors import InputError
from semanticflow_core.sim import LidarConfig, SimConfig


@dataclass(frozen=True)
class Toy(Config):
    eps: float = param(0.5, "cluster radius", lo=0.0, hi=5.0, step=0.05, lo_open=True)
    n: int = param(3, "count", lo=1, hi=10)
    name: str = param("x", "free text")
    flag: bool = param(True, "a switch")
    mode: str = param("a", "the method", choices=("a", "b"))


def test_bounds_are_checked_once_declared():
    assert Toy().eps == 0.5
    with pytest.raises(InputError, match=r"Toy.eps: must be > 0.0, got 0"):
        Toy(eps=0)
    with pytest.raises(InputError, match=r"Toy.n: must be >= 1"):
        Toy(n=0)
    with pytest.raises(InputError, match=r"<= 5.0"):
        Toy(eps=7.0)
    with pytest.raises(InputError, match="finite"):
        Toy(eps=float("nan"))


def test_field_specs_are_the_one_reading_of_the_declarations():
    specs = {s.key: s for s in field_specs(Toy())}
    assert set(specs) == {"eps", "n", "flag", "mode"}  # free text is left to config files
    eps = specs["eps"]
    # lo = 0 is open: the least valid value is one step above it.
    assert (eps.kind, eps.lo, eps.hi, eps.step, eps.lo_open) == ("float", 0.05, 5.0, 0.05, True)
    assert eps.doc == "cluster radius" and eps.widget == "slider"
    assert (specs["n"].kind, specs["n"].lo, specs["n"].hi, specs["n"].step) == ("int", 1, 10, 1)
    assert specs["flag"].widget == "checkbox"
    assert (specs["mode"].kind, specs["mode"].choices) == ("choice", ("a", "b"))
    assert field_choices(Toy, "mode") == ("a", "b") and field_choices(Toy, "name") == ()
    assert field_help(Toy, "eps") == "cluster radius (default 0.5)"
    with pytest.raises(InputError, match=r"Toy.mode: must be one of a, b, got 'c'"):
        Toy(mode="c")


def test_round_trip_nested_and_digest():
    cfg = SimConfig(frames=5, lidar=LidarConfig(beams=16))
    again = SimConfig.from_dict(cfg.to_dict())
    assert again == cfg
    assert again.digest() == cfg.digest()
    assert SimConfig(frames=6).digest() != cfg.digest()


def test_unknown_keys_and_cross_field_invariants():
    with pytest.raises(InputError, match="unknown SimConfig keys: bogus"):
        SimConfig.from_dict({"bogus": 1}, source="my.json")
    with pytest.raises(InputError, match="fov_up_deg must be above"):
        LidarConfig(fov_down_deg=-10, fov_up_deg=-20)


def test_wrong_types_are_refused_by_name():
    with pytest.raises(InputError, match=r"SimConfig.frames: must be int, got 'x'"):
        SimConfig.from_dict({"frames": "x"})
    with pytest.raises(InputError, match="Toy.n: must be int, got True"):
        Toy(n=True)
    with pytest.raises(InputError, match="must have 2 values, got 3"):
        SimConfig.from_dict({"world": {"car_speed_mps": [1, 2, 3]}})
    assert Toy(eps=1).eps == 1  # an int is a fine float


def test_load_reads_what_save_wrote_and_names_the_file(tmp_path):
    from semanticflow_core.coarse.config import PRESETS, CoarseConfig

    path = tmp_path / "c.json"
    PRESETS["seflow"].save(path)
    assert CoarseConfig.load(path) == PRESETS["seflow"]
    assert json.loads(path.read_text()) == PRESETS["seflow"].to_dict()
    path.write_text('{"ground": {"nope": 1}}')
    with pytest.raises(InputError, match="c.json: unknown GroundConfig keys: nope"):
        CoarseConfig.load(path)
    path.write_text("[1, 2]")
    with pytest.raises(InputError, match="expected a JSON object"):
        CoarseConfig.load(path)
    with pytest.raises(InputError, match="missing.json: no such file"):
        CoarseConfig.load(tmp_path / "missing.json")
