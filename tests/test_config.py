from __future__ import annotations

import pytest

from rugslam.cli import main
from rugslam.config import CONFIG_DIR, DEFAULT_HEADER, Config, load_config, to_yaml
from rugslam.errors import ConfigError


def test_default_yaml_is_rendered_from_the_models():
    """configs/default.yaml must be exactly what `rugslam config dump` prints."""
    assert (CONFIG_DIR / "default.yaml").read_text() == to_yaml(Config(), DEFAULT_HEADER)


def test_default_yaml_loads_to_defaults():
    assert load_config(CONFIG_DIR / "default.yaml") == Config()


def test_every_parameter_is_described():
    def walk(model_cls, prefix=""):
        for name, info in model_cls.model_fields.items():
            assert info.description, f"{prefix}{name} has no description"
            ann = info.annotation
            if isinstance(ann, type) and hasattr(ann, "model_fields"):
                walk(ann, f"{prefix}{name}.")

    walk(Config)


def test_overlay_and_round_trip(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("io:\n  lidar_topic: /points\n  max_image_offset_s: 0.1\n")
    cfg = load_config(path)
    assert cfg.io.lidar_topic == "/points" and cfg.io.max_image_offset_s == 0.1
    assert cfg.io.imu_topic is None
    again = tmp_path / "again.yaml"
    again.write_text(to_yaml(cfg))
    assert load_config(again) == cfg


@pytest.mark.parametrize(
    "text, message",
    [
        ("io:\n  lidar_topik: /x\n", "io.lidar_topik"),
        ("io:\n  max_image_offset_s: fast\n", "io.max_image_offset_s"),
        ("- a\n- b\n", "mapping"),
        ("io: [\n", "not valid YAML"),
    ],
)
def test_bad_config_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        load_config(path)


def test_cli_bad_config_exits_nonzero_with_one_line(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("nope: 1\n")
    assert main(["config", "dump", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rugslam: error:")
