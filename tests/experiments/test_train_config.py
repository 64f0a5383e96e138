"""Run configs: loading, ``--set`` overrides with type checks, clear errors naming the key, TOML round trip."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from experiments.config import (
    ConfigError,
    apply_overrides,
    build_algo_config,
    dump_toml,
    load_config,
    parse_value,
    resolved_document,
    validate,
)

pytestmark = pytest.mark.fast

REPO = Path(__file__).resolve().parents[2]
CONFIGS = sorted((REPO / "configs").glob("*.toml"))

BASE = {
    "algorithm": "ddpg",
    "env": {"id": "Pendulum-v1", "robots": 2, "settings": {"g": 9.81}},
    "train": {"budget": 100, "seed": 1},
    "algo": {"gamma": 0.9},
}


@dataclasses.dataclass
class ToyConfig:
    lr: float = 1e-3
    layers: tuple[int, ...] = (8, 8)
    noise: str = "ou"
    steps: int = 3
    flag: bool = False
    limit: float | None = None


def test_every_shipped_config_loads_and_names_its_algorithm_config() -> None:
    from experiments.train import algorithm_class

    names = {p.stem for p in CONFIGS}
    assert {"parallel_ddpg", "ddpg", "ppo", "a3c", "cmaes"} <= names
    for path in CONFIGS:
        cfg = load_config(path)
        assert cfg.algorithm == path.stem
        assert cfg.train.budget > 0 and cfg.env.id.startswith("gaitforge/")
        try:
            cls = algorithm_class(cfg.algorithm)
        except ConfigError:
            continue  # not implemented yet by the algorithms package: the config itself is still valid
        build_algo_config(cls.Config, cfg.algo, str(path), cfg.algorithm)


def test_per_cycle_configs_share_the_paper_budget_and_network() -> None:
    settings = None
    for name in ("parallel_ddpg", "ddpg", "ppo", "a3c"):
        cfg = load_config(REPO / "configs" / f"{name}.toml")
        assert cfg.train.budget == 21000
        assert cfg.algo[name]["hidden_sizes"] == [300, 300, 300]
        settings = settings or dict(cfg.env.settings)
        assert dict(cfg.env.settings) == settings, f"{name} learns another task than parallel_ddpg"


def test_swapping_the_algorithm_is_one_line() -> None:
    from experiments.train import algorithm_class

    cfg = load_config(REPO / "configs" / "parallel_ddpg.toml", ["algorithm=ddpg"])
    algo_cfg = build_algo_config(algorithm_class("ddpg").Config, cfg.algo, cfg.source, cfg.algorithm)
    assert type(algo_cfg).__name__ == "DDPGConfig"


def test_parse_value_reads_toml_or_falls_back_to_text() -> None:
    assert parse_value("3") == 3 and parse_value("1e-4") == 1e-4 and parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2] and parse_value('"x y"') == "x y"
    assert parse_value("Pendulum-v1") == "Pendulum-v1"


def test_overrides_set_nested_keys_and_keep_the_original() -> None:
    doc = apply_overrides(BASE, ["train.budget=5", "env.settings.g=10", "algo.tau=0.5", "env.id=CartPole-v1"])
    assert doc["train"]["budget"] == 5 and doc["env"]["settings"]["g"] == 10 and doc["algo"]["tau"] == 0.5
    assert doc["env"]["id"] == "CartPole-v1"
    assert BASE["train"]["budget"] == 100  # untouched


@pytest.mark.parametrize("override, words", [
    ("train.budget=lots", ["train.budget", "integer"]),
    ("train.budget=1.5", ["train.budget", "integer"]),
    ("env.robots=true", ["env.robots", "integer"]),
    ("algo.gamma=fast", ["algo.gamma", "number"]),
    ("nonsense.key=1", ["nonsense"]),
    ("train", ["KEY=VALUE"]),
    ("env=3", ["env", "table"]),
    ("train.budget.x=1", ["train.budget", "not a table"]),
])
def test_bad_overrides_name_the_key(override: str, words: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        apply_overrides(BASE, [override])
    for w in words:
        assert w in str(err.value)


def test_the_ray_backend_is_two_overrides() -> None:
    cfg = validate(apply_overrides(BASE, ["env.backend=ray", "env.address=auto", "env.cpus_per_robot=1"]), "my.toml")
    assert (cfg.env.backend, cfg.env.address, cfg.env.cpus_per_robot, cfg.env.restart_failed) == ("ray", "auto", 1.0, True)
    local = validate(apply_overrides(BASE, []), "my.toml").env
    assert (local.backend, local.address, local.restart_failed) == ("local", "", True)


def test_int_is_accepted_for_a_float() -> None:
    assert apply_overrides(BASE, ["algo.gamma=1"])["algo"]["gamma"] == 1


@pytest.mark.parametrize("change, words", [
    (lambda d: d.pop("algorithm"), ["algorithm is missing"]),
    (lambda d: d.pop("train"), ["[train]"]),
    (lambda d: d["train"].pop("budget"), ["train.budget is missing"]),
    (lambda d: d["train"].update(budget=0), ["train.budget", ">= 1"]),
    (lambda d: d["train"].update(budgte=3), ["train.budgte"]),
    (lambda d: d["env"].update(robots=0), ["env.robots"]),
    (lambda d: d["env"].update(workers=["tcp://a:1"]), ["env.workers", "one worker per robot"]),
    (lambda d: d["env"].update(servers="h:1"), ["env.servers", "list"]),
    (lambda d: d.update(extra=1), ["unknown key extra"]),
    (lambda d: d["env"].pop("id"), ["env.id is missing"]),
    (lambda d: d["env"].update(backend="k8s"), ["env.backend", "local, ray"]),
    (lambda d: d["env"].update(address="auto"), ["env.address", "env.backend"]),
    (lambda d: d["env"].update(backend="ray", cpus_per_robot=0), ["env.cpus_per_robot", "> 0"]),
    (lambda d: d["env"].update(backend="ray", workers=["tcp://a:1"]), ["env.workers", "ray"]),
    (lambda d: d["env"].update(restart_failed="yes"), ["env.restart_failed", "boolean"]),
])
def test_broken_configs_name_the_key(change, words: list[str]) -> None:
    doc = apply_overrides(BASE, [])
    change(doc)
    with pytest.raises(ConfigError) as err:
        validate(doc, "my.toml")
    assert "my.toml" in str(err.value)
    for w in words:
        assert w in str(err.value)


def test_file_errors_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("algorithm = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_algo_config_is_type_checked_against_the_dataclass() -> None:
    cfg = build_algo_config(ToyConfig, {"lr": 1, "layers": [4, 5, 6], "limit": 2})
    assert cfg.lr == 1.0 and isinstance(cfg.lr, float) and cfg.layers == (4, 5, 6) and cfg.limit == 2.0
    for bad, key in (({"lr": "x"}, "algo.lr"), ({"layers": [1.5]}, "algo.layers[0]"), ({"steps": 1.0}, "algo.steps"),
                     ({"flag": 1}, "algo.flag"), ({"nope": 1}, "algo.nope")):
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            build_algo_config(ToyConfig, bad)


def test_algo_sub_tables_apply_only_to_their_algorithm() -> None:
    algo = {"steps": 5, "toy": {"lr": 0.5}, "other": {"lr": "never checked"}}
    cfg = build_algo_config(ToyConfig, algo, algorithm="toy")
    assert cfg.lr == 0.5 and cfg.steps == 5
    assert build_algo_config(ToyConfig, algo, algorithm="another").lr == 1e-3
    with pytest.raises(ConfigError, match="algo.toy.lr"):
        build_algo_config(ToyConfig, {"toy": {"lr": "x"}}, algorithm="toy")


def test_resolved_document_round_trips_through_toml() -> None:
    cfg = validate(BASE)
    doc = resolved_document(cfg, ToyConfig(layers=(3,)))
    text = dump_toml(doc)
    back = tomllib.loads(text)
    assert back["algo"] == {"lr": 1e-3, "layers": [3], "noise": "ou", "steps": 3, "flag": False}
    assert back["env"] == BASE["env"] and back["train"] == BASE["train"]
    assert validate(back).train.budget == 100
    odd = {"a": {"key with space": 'quote " and \\ backslash', "nan": float("nan"), "empty": {}}}
    again = tomllib.loads(dump_toml(odd))
    assert again["a"]["key with space"] == odd["a"]["key with space"] and again["a"]["empty"] == {}
