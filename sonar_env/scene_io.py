"""Scenes as JSON: the emulator's SET_SCENE / GET_SCENE payload and ``--scene FILE``.

The format (floats written with Python's shortest round-trip repr, so a scene survives
JSON bit for bit)::

    {"cylinders": [{"x": 0.6, "y": 0.0, "radius": 0.0125}, ...],
     "walls": [{"start": [x0, y0], "end": [x1, y1]}, ...]}

On reading, a cylinder may also be a list ``[x, y]`` or ``[x, y, radius]``, a wall a list
``[[x0, y0], [x1, y1]]``, and ``"poles"`` is accepted for ``"cylinders"``. ``{}`` is the empty
scene (a background capture).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sonar_env.scene import PAPER_CYLINDER_RADIUS, Cylinder, Scene, Wall


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The JSON-ready dict of ``scene``."""
    return {
        "cylinders": [{"x": c.x, "y": c.y, "radius": c.radius} for c in scene.cylinders],
        "walls": [{"start": list(w.start), "end": list(w.end)} for w in scene.walls],
    }


def scene_to_json(scene: Scene) -> str:
    """``scene`` as compact JSON text."""
    return json.dumps(scene_to_dict(scene), separators=(",", ":"))


def _cylinder(item: Any, i: int) -> Cylinder:
    try:
        if isinstance(item, dict):
            unknown = set(item) - {"x", "y", "radius"}
            if unknown:
                raise ValueError(f"unknown keys {sorted(unknown)}")
            return Cylinder(
                float(item["x"]), float(item["y"]), float(item.get("radius", PAPER_CYLINDER_RADIUS))
            )
        values = [float(v) for v in item]
        if len(values) not in (2, 3):
            raise ValueError(f"{len(values)} numbers")
        return Cylinder(*values)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"scene cylinder {i} must be {{'x', 'y', 'radius'}} or [x, y(, radius)] in metres "
            f"({exc})"
        ) from None


def _wall(item: Any, i: int) -> Wall:
    try:
        if isinstance(item, dict):
            start, end = item["start"], item["end"]
        else:
            start, end = item
        return Wall(
            (float(start[0]), float(start[1])),
            (float(end[0]), float(end[1])),
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ValueError(
            f"scene wall {i} must be {{'start': [x, y], 'end': [x, y]}} in metres ({exc})"
        ) from None


def scene_from_dict(data: Any) -> Scene:
    """Build a scene from the dict form (see the module docstring).

    Raises:
        ValueError: On anything that is not a scene, naming the bad entry.
    """
    if not isinstance(data, dict):
        raise ValueError(f"a scene is a JSON object, got {type(data).__name__}")
    unknown = set(data) - {"cylinders", "poles", "walls"}
    if unknown:
        raise ValueError(f"a scene has 'cylinders' and 'walls'; unknown keys: {sorted(unknown)}")
    cylinders = data.get("cylinders", data.get("poles", []))
    walls = data.get("walls", [])
    if not isinstance(cylinders, list) or not isinstance(walls, list):
        raise ValueError("a scene's 'cylinders' and 'walls' must be JSON lists")
    return Scene(
        [_cylinder(c, i) for i, c in enumerate(cylinders)],
        [_wall(w, i) for i, w in enumerate(walls)],
    )


def scene_from_json(text: str | bytes) -> Scene:
    """Parse JSON text into a scene.

    Raises:
        ValueError: If the text is not JSON or not a scene.
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"scene is not valid JSON: {exc}") from None
    return scene_from_dict(data)


def load_scene(path: str | Path) -> Scene:
    """Read a scene JSON file.

    Raises:
        ValueError: If the file is not a scene (the message names the file).
        OSError: If it cannot be read.
    """
    try:
        return scene_from_json(Path(path).read_text())
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` as JSON to ``path``."""
    Path(path).write_text(json.dumps(scene_to_dict(scene), indent=2) + "\n")
