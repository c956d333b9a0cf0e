"""The mission's terrain.source option: which depth source the terrain step uses."""

import pytest

from heteronav.errors import InputError
from heteronav.mission.config import TERRAIN_SOURCES, TerrainSettings


def test_terrain_source_is_checked_and_named():
    assert TerrainSettings().source == "auto"
    for s in TERRAIN_SOURCES:
        assert TerrainSettings(source=s).source == s
    with pytest.raises(InputError, match="^terrain.source"):
        TerrainSettings(source="lidar")


def test_source_name_follows_the_survey(monkeypatch):
    from types import SimpleNamespace

    from heteronav.mission.steps import terrain_source_name

    def inputs(source, pairs, kind="folder"):
        return SimpleNamespace(config=SimpleNamespace(terrain=TerrainSettings(source=source)),
                               survey=SimpleNamespace(pairs=pairs, kind=kind, telemetry=(1, 2, 3)))

    assert terrain_source_name(inputs("auto", ())) == "motion stereo"
    assert terrain_source_name(inputs("auto", (), "jpeg")) == "rig stereo"  # then skipped: no rig pairs
    assert terrain_source_name(inputs("motion", (), "jpeg")) == "motion stereo"
    assert terrain_source_name(inputs("auto", ("p",))) == "rig stereo"
    assert terrain_source_name(inputs("motion", ("p",))) == "motion stereo"
    assert terrain_source_name(inputs("rig", ("p",))) == "rig stereo"
