"""Config loading: defaults, overrides, and errors that name the file, key and a suggestion."""

from __future__ import annotations

from pathlib import Path

import pytest

from usar_swarm.base.config import ConfigError, config_from_yaml_text, dump_config, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "run.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.yaml")))
def test_every_shipped_config_loads(name: str) -> None:
    cfg = load_config(CONFIGS / name)
    assert cfg.robots.count >= 1


def test_seed_world_sizes_ship() -> None:
    sizes = {
        tuple(load_config(CONFIGS / f"world_{s}x{s}.yaml").world.size_m) for s in (20, 30, 40, 60)
    }
    assert sizes == {(20, 20), (30, 30), (40, 40), (60, 60)}


def test_unknown_key_names_file_path_and_suggestion(tmp_path: Path) -> None:
    path = write(tmp_path, "robots:\n  cuont: 3\n")
    with pytest.raises(
        ConfigError, match=r"run\.yaml: robots\.cuont: unknown key \(did you mean 'count'\?\)"
    ):
        load_config(path)


def test_unknown_nested_key(tmp_path: Path) -> None:
    path = write(tmp_path, "sensors:\n  lidar:\n    horizontal_resolutoin: 900\n")
    with pytest.raises(
        ConfigError,
        match=r"sensors\.lidar\.horizontal_resolutoin: unknown key "
        r"\(did you mean 'horizontal_resolution'\?\)",
    ):
        load_config(path)


def test_unknown_section(tmp_path: Path) -> None:
    path = write(tmp_path, "sensor:\n  lidar: {}\n")
    with pytest.raises(ConfigError, match=r"sensor: unknown key \(did you mean 'sensors'\?\)"):
        load_config(path)


def test_invalid_value_names_key(tmp_path: Path) -> None:
    path = write(tmp_path, "run:\n  mode: turbo\n")
    with pytest.raises(ConfigError, match=r"run\.mode: must be 'realtime', 'fast' or 'lockstep'"):
        load_config(path)


def test_negative_count(tmp_path: Path) -> None:
    path = write(tmp_path, "robots:\n  count: 0\n")
    with pytest.raises(
        ConfigError, match=r"robots\.count: Input should be greater than or equal to 1"
    ):
        load_config(path)


def test_unknown_robot_model_suggests(tmp_path: Path) -> None:
    path = write(tmp_path, "robots:\n  model: jackl\n")
    with pytest.raises(
        ConfigError, match=r"robots\.model: unknown robot model 'jackl' \(did you mean 'jackal'\?\)"
    ):
        load_config(path)


def test_bad_yaml_names_file(tmp_path: Path) -> None:
    path = write(tmp_path, "run: [unclosed\n")
    with pytest.raises(ConfigError, match=r"run\.yaml: not valid YAML"):
        load_config(path)


def test_control_tick_must_be_whole_steps(tmp_path: Path) -> None:
    path = write(tmp_path, "run:\n  physics_dt_s: 0.003\n  control_dt_s: 0.1\n")
    with pytest.raises(
        ConfigError, match=r"run: Value error, control_dt_s \(0.1\) must be a whole multiple"
    ):
        load_config(path)


def test_overrides_apply_and_are_validated(tmp_path: Path) -> None:
    path = write(tmp_path, "robots:\n  count: 2\n")
    assert load_config(path, overrides={"robots.count": 5}).robots.count == 5
    with pytest.raises(ConfigError, match=r"robots\.count: Input should be a valid integer"):
        load_config(path, overrides={"robots.count": "many"})


def test_explicit_start_needs_poses(tmp_path: Path) -> None:
    path = write(tmp_path, "robots:\n  count: 2\n  start: explicit\n  poses: [[0, 0, 0]]\n")
    with pytest.raises(ConfigError, match=r"start 'explicit' needs 2 poses, got 1"):
        load_config(path)


def test_effective_config_round_trips(tmp_path: Path) -> None:
    cfg = load_config(CONFIGS / "demo.yaml")
    again = config_from_yaml_text(dump_config(cfg))
    assert again == cfg
    assert again.robots.model.name == "jackal"
    assert Path(again.robots.model.urdf).is_file()


def test_husky_model_resolves_pybullet_data() -> None:
    cfg = load_config(CONFIGS / "husky_demo.yaml")
    assert cfg.robots.model.urdf == "pybullet_data:husky/husky.urdf"


def test_prior_map_path_is_relative_to_the_config(tmp_path: Path) -> None:
    """A known-map path in a user's config is found next to the config, wherever the run
    starts; a missing one is a config error that names the key before any process starts."""
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "floor.yaml").write_text("image: floor.pgm\nresolution: 0.1\n")
    cfg_file = tmp_path / "run.yaml"
    cfg_file.write_text("agent:\n  mapping:\n    prior_map: maps/floor.yaml\n")
    cfg = load_config(cfg_file)
    assert cfg.agent.mapping.prior_map == (tmp_path / "maps" / "floor.yaml").resolve()

    cfg_file.write_text("agent:\n  mapping:\n    prior_map: maps/missing.yaml\n")
    with pytest.raises(ConfigError, match=r"run\.yaml: agent\.mapping\.prior_map"):
        load_config(cfg_file)


def test_a_scenario_file_is_stored_as_its_events_so_a_copied_run_folder_replays(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "cuts.yaml").write_text(
        "events:\n  - {kind: partition, t_start_s: 3, t_end_s: 8, groups: [[r1]]}\n"
    )
    (src / "run.yaml").write_text(
        "scenario:\n  file: cuts.yaml\n  events:\n    - {kind: blackout, t_start_s: 10}\n"
    )
    config = load_config(src / "run.yaml")
    assert config.scenario.file is None
    assert [e.kind for e in config.scenario.events] == ["partition", "blackout"]
    # The effective config names no file; it loads from anywhere once the scenario is gone
    saved = dump_config(config)
    assert "cuts.yaml" not in saved and str(src) not in saved
    (src / "cuts.yaml").unlink()
    copy = tmp_path / "copied_run" / "config.yaml"
    copy.parent.mkdir()
    copy.write_text(saved)
    again = load_config(copy)
    assert again.scenario.events == config.scenario.events
    assert dump_config(again) == saved


def test_a_bad_scenario_file_is_reported_against_that_file(tmp_path):
    (tmp_path / "cuts.yaml").write_text("events:\n  - {kind: partition, t_start_s: 1}\n")
    (tmp_path / "run.yaml").write_text("scenario:\n  file: cuts.yaml\n")
    with pytest.raises(ConfigError, match=r"cuts\.yaml: events\.0\.groups: a partition needs"):
        load_config(tmp_path / "run.yaml")
