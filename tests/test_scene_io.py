"""Scene JSON is read strictly and within limits: every refusal a SceneError (a ValueError)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sonar_env.errors import SonarEnvError
from sonar_env.scene import Cylinder, Scene, Wall
from sonar_env.scene_io import (
    MAX_SCENE_BYTES,
    MAX_SCENE_DEPTH,
    MAX_SCENE_OBJECTS,
    SceneError,
    load_scene,
    scene_from_dict,
    scene_from_json,
    scene_to_json,
)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('{"cylinders": [[true, 0.5]]}', "JSON number, got true"),
        ('{"cylinders": [["0.6", 0.5]]}', 'JSON number, got "0.6"'),
        ('{"cylinders": [{"x": 0.6, "y": false}]}', "y must be a JSON number"),
        ('{"cylinders": [{"x": 0.6, "y": null}]}', "JSON number, got null"),
        ('{"cylinders": [[0.6, 0.5]], "poles": [[0.7, 0.5]]}', "not both"),
        ('{"walls": [[[0, 0, 5], [1, 0]]]}', r"start must be \[x, y\]"),
        ('{"walls": [{"start": [0, 0], "end": [1, 0, 2]}]}', r"end must be \[x, y\]"),
        ('{"walls": [[[0, 0], [1, 0], [2, 0]]]}', "wall 0 must be"),
        ('{"walls": [{"start": [0, 0], "end": [1, 0], "height": 1}]}', "got keys"),
        ('{"cylinders": [[0.6, 0.5, 0.01, 7]]}', "cylinder 0 must be"),
        ('{"cylinders": [{"x": 0.6}]}', "lacks"),
        ('{"cylinders": [[NaN, 0.5]]}', "NaN"),
        ('{"cylinders": [[Infinity, 0.5]]}', "Infinity"),
        ('{"cylinders": [[1e999, 0.5]]}', "finite"),
        ('{"cylinders": [[0.6, 0.5]], "cylinders": []}', "repeats the keys"),
        ('{"cylinders": [[0.6, 0.5, -1]]}', "radius"),
        ('{"robots": []}', "unknown keys"),
        ("[]", "JSON object"),
        ("{", "not valid JSON"),
    ],
)
def test_scene_json_refuses_what_is_not_a_scene(text: str, reason: str) -> None:
    with pytest.raises(SceneError, match=reason) as err:
        scene_from_json(text)
    assert isinstance(err.value, ValueError) and isinstance(err.value, SonarEnvError)


def test_scene_json_still_reads_every_documented_form() -> None:
    scene = scene_from_json(
        '{"poles": [[0.6, 0], [0.7, 0.1, 0.02], {"x": 1, "y": 2}],'
        ' "walls": [[[0, 0], [1, 0]], {"start": [0, 1], "end": [1, 1]}]}'
    )
    assert scene.cylinders[0] == Cylinder(0.6, 0.0)
    assert scene.cylinders[1] == Cylinder(0.7, 0.1, 0.02)
    assert list(scene.walls) == [Wall((0.0, 0.0), (1.0, 0.0)), Wall((0.0, 1.0), (1.0, 1.0))]
    big = Scene([Cylinder(0.1 * i, 0.0) for i in range(1, 200)])
    assert scene_from_json(scene_to_json(big)) == big
    assert scene_from_json(b"{}") == Scene()


def test_scene_json_limits_depth_size_and_count() -> None:
    deep = "[" * 5000 + "]" * 5000  # a RecursionError in json.loads before the limit
    with pytest.raises(SceneError, match="nests deeper"):
        scene_from_json(deep)
    with pytest.raises(SceneError, match="nests deeper"):
        scene_from_json(
            '{"cylinders": ' + "[" * (MAX_SCENE_DEPTH + 1) + "]" * (MAX_SCENE_DEPTH + 1) + "}"
        )
    # Brackets inside strings are not nesting.
    with pytest.raises(SceneError, match="unknown keys"):
        scene_from_json(json.dumps({"[" * 100: 1}))
    with pytest.raises(SceneError, match="bytes is over"):
        scene_from_json(" " * (MAX_SCENE_BYTES + 1))
    many = {"cylinders": [[0.6, 0.0]] * (MAX_SCENE_OBJECTS + 1)}
    with pytest.raises(SceneError, match="objects"):
        scene_from_dict(many)
    with pytest.raises(SceneError, match="UTF-8"):
        scene_from_json(b"\xff{}")


def test_load_scene_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"cylinders": [[true, 0.5]]}')
    with pytest.raises(SceneError, match=r"bad\.json: scene cylinder 0"):
        load_scene(bad)


@pytest.mark.parametrize(
    "text",
    [
        '{"cylinders": [[true, 0.5]]}',
        '{"cylinders": [["0.6", 0.5]]}',
        '{"cylinders": [[0.6, 0.5]], "poles": [[0.7, 0.5]]}',
        '{"walls": [[[0, 0, 5], [1, 0]]]}',
    ],
)
def test_board_emulate_refuses_a_bad_scene_in_one_line(tmp_path: Path, text: str) -> None:
    path = tmp_path / "scene.json"
    path.write_text(text)
    cmd = [sys.executable, "-m", "sonar_env.cli", "board", "emulate", "--scene", str(path)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert (
        len(lines) == 1 and lines[0].startswith("sonar-env: error: ") and "scene.json" in lines[0]
    )
