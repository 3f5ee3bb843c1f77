"""Scenes as JSON: the emulator's SET_SCENE / GET_SCENE payload and ``--scene FILE``.

The format (floats written with Python's shortest round-trip repr, so a scene survives
JSON bit for bit)::

    {"cylinders": [{"x": 0.6, "y": 0.0, "radius": 0.0125}, ...],
     "walls": [{"start": [x0, y0], "end": [x1, y1]}, ...]}

On reading, a cylinder may also be a list ``[x, y]`` or ``[x, y, radius]``, a wall a list
``[[x0, y0], [x1, y1]]``, and ``"poles"`` is accepted for ``"cylinders"`` (never both). ``{}``
is the empty scene (a background capture). Reading is strict (``tests/test_scene_io.py``):
numbers are JSON numbers, finite; a point is two of them; no key is repeated or unknown;
the text is bounded in size, nesting depth and object count, so no input can exhaust the
reader (the emulator parses SET_SCENE payloads with it). Every refusal is a
:class:`SceneError`, a ``ValueError``.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from sonar_env.errors import SonarEnvError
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


class SceneError(SonarEnvError, ValueError):
    """Scene JSON that is not a scene: the message names the entry and the form wanted."""


#: Most nested brackets a scene's JSON may open; a scene needs 4 (walls > wall > point).
MAX_SCENE_DEPTH = 8
#: Largest scene JSON read, bytes (a SET_SCENE payload is at most 16 KiB anyway).
MAX_SCENE_BYTES = 4 * 1024 * 1024
#: Most cylinders plus walls in one scene.
MAX_SCENE_OBJECTS = 10_000

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_BRACKET = re.compile(r"[\[\]{}]")


def _number(value: Any, what: str) -> float:
    # JSON's true is Python's 1 and "0.6" floats fine: neither is a coordinate.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{what} must be a JSON number, got {json.dumps(value)[:40]}")
    try:
        number = float(value)
    except OverflowError:
        raise SceneError(f"{what} is too large for a float: {value}") from None
    if not math.isfinite(number):
        raise SceneError(f"{what} must be finite, got {value}")
    return number


def _cylinder(item: Any, i: int) -> Cylinder:
    what = f"scene cylinder {i}"
    form = "{'x', 'y', 'radius'} or [x, y(, radius)] in metres"
    try:
        if isinstance(item, dict):
            unknown = set(item) - {"x", "y", "radius"}
            if unknown or not {"x", "y"} <= set(item):
                raise SceneError(
                    f"{what} must be {form} (unknown keys {sorted(unknown)})"
                    if unknown
                    else f"{what} must be {form} (it lacks {sorted({'x', 'y'} - set(item))})"
                )
            return Cylinder(
                _number(item["x"], f"{what} x"),
                _number(item["y"], f"{what} y"),
                _number(item.get("radius", PAPER_CYLINDER_RADIUS), f"{what} radius"),
            )
        if not isinstance(item, list) or len(item) not in (2, 3):
            raise SceneError(f"{what} must be {form}, got {json.dumps(item)[:60]}")
        return Cylinder(*(_number(v, f"{what} value {k}") for k, v in enumerate(item)))
    except SceneError:
        raise
    except ValueError as exc:  # the Cylinder's own checks (radius > 0)
        raise SceneError(f"{what}: {exc}") from None


def _point(value: Any, what: str) -> tuple[float, float]:
    # Exactly two numbers: a third coordinate would be dropped without a word.
    if not isinstance(value, list) or len(value) != 2:
        raise SceneError(f"{what} must be [x, y] in metres, got {json.dumps(value)[:60]}")
    return (_number(value[0], f"{what} x"), _number(value[1], f"{what} y"))


def _wall(item: Any, i: int) -> Wall:
    what = f"scene wall {i}"
    form = "{'start': [x, y], 'end': [x, y]} or [[x, y], [x, y]] in metres"
    if isinstance(item, dict):
        if set(item) != {"start", "end"}:
            raise SceneError(f"{what} must be {form}, got keys {sorted(item)}")
        start, end = item["start"], item["end"]
    elif isinstance(item, list) and len(item) == 2:
        start, end = item
    else:
        raise SceneError(f"{what} must be {form}, got {json.dumps(item)[:60]}")
    try:
        return Wall(_point(start, f"{what} start"), _point(end, f"{what} end"))
    except SceneError:
        raise
    except ValueError as exc:  # the Wall's own checks (a length)
        raise SceneError(f"{what}: {exc}") from None


def scene_from_dict(data: Any) -> Scene:
    """Build a scene from the dict form (see the module docstring), strictly.

    Numbers are JSON numbers (not ``true``, not ``"0.6"``) and finite; a point is exactly
    two of them; ``poles`` and ``cylinders`` are one field under two names, so both at once
    is refused rather than one of them ignored.

    Raises:
        SceneError: On anything that is not a scene, naming the bad entry (a ValueError).
    """
    if not isinstance(data, dict):
        raise SceneError(f"a scene is a JSON object, got {type(data).__name__}")
    unknown = set(data) - {"cylinders", "poles", "walls"}
    if unknown:
        raise SceneError(f"a scene has 'cylinders' and 'walls'; unknown keys: {sorted(unknown)}")
    if "cylinders" in data and "poles" in data:
        raise SceneError(
            "a scene has 'cylinders' or 'poles' (the same field), not both: merge them into "
            "'cylinders'"
        )
    cylinders = data.get("cylinders", data.get("poles", []))
    walls = data.get("walls", [])
    if not isinstance(cylinders, list) or not isinstance(walls, list):
        raise SceneError("a scene's 'cylinders' and 'walls' must be JSON lists")
    if len(cylinders) + len(walls) > MAX_SCENE_OBJECTS:
        raise SceneError(
            f"a scene of {len(cylinders)} cylinders and {len(walls)} walls is more than "
            f"{MAX_SCENE_OBJECTS} objects"
        )
    return Scene(
        [_cylinder(c, i) for i, c in enumerate(cylinders)],
        [_wall(w, i) for i, w in enumerate(walls)],
    )


def _check_depth(text: str) -> None:
    # Before json.loads: its recursion (RecursionError) must never see a 5000-deep text.
    depth = 0
    for m in _BRACKET.finditer(_STRING.sub('""', text)):
        depth += 1 if m.group() in "[{" else -1
        if depth > MAX_SCENE_DEPTH:
            raise SceneError(
                f"scene JSON nests deeper than {MAX_SCENE_DEPTH} levels; a scene needs 4"
            )


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [k for k, _ in pairs]
    if len(set(keys)) != len(keys):
        twice = sorted({k for k in keys if keys.count(k) > 1})
        raise SceneError(f"scene JSON repeats the keys {twice}; one would be dropped")
    return dict(pairs)


def _no_constant(name: str) -> Any:
    raise SceneError(f"scene JSON holds {name}, not a number")


def scene_from_json(text: str | bytes) -> Scene:
    """Parse JSON text into a scene, within size, depth and count limits.

    Raises:
        SceneError: If the text is too long (over ``MAX_SCENE_BYTES``), nests deeper than
            ``MAX_SCENE_DEPTH``, is not JSON or is not a scene (a ValueError).
    """
    if len(text) > MAX_SCENE_BYTES:
        raise SceneError(f"scene JSON of {len(text)} bytes is over {MAX_SCENE_BYTES}")
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise SceneError(f"scene JSON is not UTF-8 ({exc})") from None
    _check_depth(text)
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise SceneError(f"scene is not valid JSON: {exc}") from None
    except RecursionError:  # belt and braces: _check_depth bounds the nesting already
        raise SceneError("scene JSON nests too deep") from None
    return scene_from_dict(data)


def load_scene(path: str | Path) -> Scene:
    """Read a scene JSON file.

    Raises:
        SceneError: If the file is not a scene (the message names the file).
        OSError: If it cannot be read.
    """
    p = Path(path)
    if p.is_file() and p.stat().st_size > MAX_SCENE_BYTES:
        raise SceneError(f"{path}: {p.stat().st_size} bytes is over {MAX_SCENE_BYTES} for a scene")
    try:
        return scene_from_json(p.read_bytes())
    except SceneError as exc:
        raise SceneError(f"{path}: {exc}") from None


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` as JSON to ``path``."""
    Path(path).write_text(json.dumps(scene_to_dict(scene), indent=2) + "\n")
