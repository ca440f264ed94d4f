from dataclasses import dataclass, field
from typing import Optional

import pytest

from nbdi.config import ConfigError, apply_override, dump_config, load_config, save_config


@dataclass
class Inner:
    lr: float = 1e-3
    hidden: list[int] = field(default_factory=lambda: [128, 128])


@dataclass
class Outer:
    seed: int = 0
    name: str = "x"
    threshold: Optional[float] = None
    fast: bool = False
    model: Inner = field(default_factory=Inner)
    extra: dict = field(default_factory=dict)  # free-form, as a pipeline's stage sections


def test_defaults_yaml_then_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("seed: 3\nmodel:\n  lr: 0.01\n")
    cfg = load_config(Outer, p, ["model.hidden=[64]", "threshold=0.3", "fast=true"])
    assert cfg.seed == 3 and cfg.model.lr == 0.01 and cfg.model.hidden == [64]
    assert cfg.threshold == 0.3 and cfg.fast is True and cfg.name == "x"


def test_saved_config_reloads_identically(tmp_path):
    cfg = load_config(Outer, None, ["seed=9", "model.lr=5e-4"])
    save_config(cfg, tmp_path / "config.yaml")
    assert load_config(Outer, tmp_path / "config.yaml") == cfg
    assert "lr: 0.0005" in dump_config(cfg)


@pytest.mark.parametrize("override, message", [
    ("sed=1", "unknown key 'sed'"),
    ("seed=abc", "seed: expected an integer, found 'abc'"),
    ("model.lr=fast", "model.lr: expected a number"),
    ("fast=3", "fast: expected true/false"),
    ("seed", "must look like key=value"),
    ("seed.x=1", "'seed' is not a config section"),
])
def test_bad_overrides(override, message):
    with pytest.raises(ConfigError, match=message):
        apply_override(Outer(), override)


def test_free_form_sections_take_new_keys_and_typed_ones_do_not():
    """A dict field takes keys it does not hold yet (nested ones too); a dataclass field, nested
    or not, keeps refusing unknown keys."""
    cfg = apply_override(apply_override(Outer(), "extra.threads=1"), "extra.sac.update=reference")
    assert cfg.extra == {"threads": 1, "sac": {"update": "reference"}}
    assert apply_override(cfg, "extra.threads=2").extra["threads"] == 2
    with pytest.raises(ConfigError, match="unknown key 'model.depth'"):
        apply_override(cfg, "model.depth=3")
    with pytest.raises(ConfigError, match="'threads' is not a config section"):
        apply_override(cfg, "extra.threads.x=1")


def test_bad_yaml_files(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("model:\n  depth: 3\n")
    with pytest.raises(ConfigError, match=r"c.yaml: model: unknown key\(s\) \['depth'\]"):
        load_config(Outer, p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(Outer, p)
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(Outer, tmp_path / "none.yaml")


def test_old_sac_config_keys_load_as_the_update_they_ran():
    from nbdi.config import from_dict
    from nbdi.rl.sac import SACConfig

    assert from_dict(SACConfig, {"fused": False, "compile": False}).update == "reference"
    assert from_dict(SACConfig, {"fused": True, "compile": False, "precision": "fp32"}).update == "analytic"
    assert from_dict(SACConfig, {"fused": True, "compile": True}).update == "compiled"
    assert from_dict(SACConfig, {}).update == "auto"


@pytest.mark.parametrize("module, cls, override, key", [
    ("nbdi.novelty.train", "NoveltyFitConfig", "lr=0", "lr"),
    ("nbdi.novelty.train", "NoveltyFitConfig", "val_fraction=1.5", "val_fraction"),
    ("nbdi.skills.train", "SkillFitConfig", "batch_size=0", "batch_size"),
    ("nbdi.skills.train", "SkillFitConfig", "max_skill_length=0", "max_skill_length"),
    ("nbdi.collect.maze", "MazeCollectConfig", "episodes=-3", "episodes"),
    ("nbdi.collect.maze", "MazeCollectConfig", "noise=-1", "noise"),
    ("nbdi.collect.kitchen", "KitchenCollectConfig", "workers=0", "workers"),
    ("nbdi.rl.train", "RLConfig", "sac.tau=2", "sac.tau"),
])
def test_configs_check_their_ranges_when_built(module, cls, override, key):
    import importlib

    from nbdi.config import ConfigError, load_config

    config_class = getattr(importlib.import_module(module), cls)
    with pytest.raises(ConfigError, match=f"^{key}: expected"):
        load_config(config_class, None, [override])
    load_config(config_class)  # the defaults are in range
