"""ROS 2 messages and bags without ROS: the typed messages, the bags, replay-path."""

from __future__ import annotations

import json
import math
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

from recon import RoiGrid
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap, WorldGrid

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag2 import Reader, Writer  # noqa: E402

from sonar_env.integrations import ros2  # noqa: E402

TS = ros2.typestore()
T = TS.types
EXAMPLE = Path(__file__).parents[2] / "examples" / "mujoco_diff_drive.py"


def _messages(bag: Path) -> dict[str, list]:
    """Every message of a bag, deserialised with the typestore, by topic."""
    got: dict[str, list] = {}
    with Reader(bag) as reader:
        for c, t, raw in reader.messages():
            got.setdefault(c.topic, []).append((t, TS.deserialize_cdr(raw, c.msgtype)))
        assert {c.topic: c.msgtype for c in reader.connections} == ros2.TOPICS
    return got


def _pose(transform) -> Pose:
    p = transform.translation
    return Pose(p.x, p.y, ros2.quaternion_yaw(transform.rotation))


# ---------------------------------------------------------------- messages
def test_grid_nests_as_the_ros2_message_field_for_field_and_serialises():
    def fields(msgtype: str) -> list[str]:
        return [name for name, _ in TS.fielddefs[msgtype][1]]

    m = OccupancyMap(WorldGrid(1.0, 0.5, 0.25, (0.5, -0.25)), RoiGrid(2, 2, 0.25, (0.5, 0.0)))
    m.fuse(Pose(), np.array([True, False, False, False]))
    grid = m.to_occupancy_grid(stamp=2.25)
    assert list(grid.message()) == fields("nav_msgs/msg/OccupancyGrid")
    assert list(grid)[:3] == fields("nav_msgs/msg/OccupancyGrid")  # the flat keys follow
    assert list(grid["header"]) == fields("std_msgs/msg/Header")
    assert list(grid["header"]["stamp"]) == fields("builtin_interfaces/msg/Time")
    assert list(grid["info"]) == fields("nav_msgs/msg/MapMetaData")
    assert list(grid["info"]["origin"]) == fields("geometry_msgs/msg/Pose")
    assert list(grid["info"]["origin"]["position"]) == fields("geometry_msgs/msg/Point")
    assert list(grid["info"]["origin"]["orientation"]) == fields("geometry_msgs/msg/Quaternion")
    raw = TS.serialize_cdr(ros2.occupancy_grid_msg(m, 2.25), "nav_msgs/msg/OccupancyGrid")
    back = TS.deserialize_cdr(raw, "nav_msgs/msg/OccupancyGrid")
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (2, 250_000_000)
    assert (back.info.width, back.info.height, back.info.resolution) == (4, 2, 0.25)
    assert (back.info.origin.position.x, back.info.origin.position.y) == (0.5, -0.25)
    np.testing.assert_array_equal(back.data, grid["data"])
    assert (back.data >= 0).sum() > 0 and (back.data == -1).sum() > 0


def test_a_dict_missing_a_field_is_refused():
    with pytest.raises(ValueError, match="has the fields"):
        ros2.message("builtin_interfaces/msg/Time", {"sec": 1})


def test_capture_layout_indexes_as_documented():
    echoes = np.arange(4 * 3 * 5, dtype=float).reshape(4, 3, 5)
    msg = ros2.capture_msg(echoes)
    dims = msg.layout.dim
    assert [(d.label, d.size, d.stride) for d in dims] == [
        ("tx", 4, 60),
        ("rx", 3, 15),
        ("sample", 5, 5),
    ]
    t, r, s = 2, 1, 3
    assert msg.data[t * dims[1].stride + r * dims[2].stride + s] == echoes[t, r, s]


def test_tf_chain_composes_to_the_estimate_and_keeps_the_truth(tmp_path):
    estimate, odometry, truth = Pose(1.0, 2.0, 0.3), Pose(1.1, 1.9, 0.2), Pose(1.01, 2.0, 0.31)
    with ros2.SonarBag(tmp_path / "bag") as bag:
        bag.tf(0.5, estimate, odometry=odometry, truth=truth)
        bag.detections(0.5, np.array([[0.6, 0.0], [0.61, 0.0125]]), np.array([2.0, 3.0]))
    got = _partial(tmp_path / "bag")
    (t, tf), (_, cloud) = got["/tf"][0], got["/sonar/detections"][0]
    assert t == 500_000_000
    frames = {(x.header.frame_id, x.child_frame_id): _pose(x.transform) for x in tf.transforms}
    world_odom, odom_bar = frames["world", "odom"], frames["odom", "sonar_bar"]
    chained = world_odom.compose(odom_bar.x, odom_bar.y, odom_bar.heading)
    np.testing.assert_allclose(chained.as_array(), estimate.as_array(), atol=1e-12)
    np.testing.assert_allclose(odom_bar.as_array(), odometry.as_array(), atol=1e-12)
    np.testing.assert_allclose(frames["world", "sonar_bar_truth"].as_array(), truth.as_array())
    assert cloud.header.frame_id == "sonar_bar" and cloud.width == 2
    np.testing.assert_allclose(
        ros2.cloud_points(cloud), [[0.6, 0.0, 0.0, 2.0], [0.61, 0.0125, 0.0, 3.0]], rtol=1e-6
    )


def _partial(bag: Path) -> dict[str, list]:
    got: dict[str, list] = {}
    with Reader(bag) as reader:
        for c, t, raw in reader.messages():
            got.setdefault(c.topic, []).append((t, TS.deserialize_cdr(raw, c.msgtype)))
    return got


def test_a_bag_is_not_written_over_an_existing_folder(tmp_path):
    with pytest.raises(ValueError, match="exists"):
        ros2.SonarBag(tmp_path)


# ---------------------------------------------------------------- the MuJoCo example's bag
def test_example_rosbag_replays_with_the_last_map_equal_to_the_sensors(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    example = runpy.run_path(str(EXAMPLE), run_name="mujoco_diff_drive_example")
    bag = tmp_path / "run_bag"
    argv = ["--actions", "2", "--rosbag", str(bag), "--out", str(tmp_path / "fig.png")]
    monkeypatch.setattr(sys, "argv", ["mujoco_diff_drive.py", *argv])
    assert example["main"]() == 0
    # The same seeded run again, without a bag: its sensor's map is the bag's last /map.
    run = example["simulate"]("heuristic", 2)
    got = _messages(bag)
    n = run.sonar.readings
    assert n > 10
    assert {topic: len(v) for topic, v in got.items()} == {topic: n for topic in ros2.TOPICS}
    expected = run.sonar.map.to_occupancy_grid("world", got["/map"][-1][0] * 1e-9)
    last = got["/map"][-1][1]
    assert last.header.frame_id == "world"
    assert (last.info.width, last.info.height) == (
        expected["info"]["width"],
        expected["info"]["height"],
    )
    np.testing.assert_array_equal(last.data, expected["data"])
    assert (last.data > 50).sum() > 0  # the poles are on it
    # Stamped on the simulated clock: readings 0.229 s apart (the v1 ROI's period).
    stamps = np.array([t for t, _ in got["/map"]]) * 1e-9
    np.testing.assert_allclose(np.diff(stamps), run.sonar.period, atol=2e-3)
    assert stamps[-1] <= run.data.time
    # Fused at the truth: the TF's estimate is the truth, its odometry the robot's.
    for _, tf in got["/tf"][-3:]:
        frames = {x.child_frame_id: _pose(x.transform) for x in tf.transforms}
        odom = frames["sonar_bar"]
        chained = frames["odom"].compose(odom.x, odom.y, odom.heading)
        np.testing.assert_allclose(chained.as_array(), frames["sonar_bar_truth"].as_array())
        assert math.hypot(odom.x - chained.x, odom.y - chained.y) < 0.02
    capture = got["/sonar/capture"][-1][1]
    assert [d.size for d in capture.layout.dim] == [4, 4, 1024]


# ---------------------------------------------------------------- replay-path
POLES = ((0.75, 0.50), (0.85, 0.50))


def _odometry(t: float, pose: Pose):
    stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t % 1) * 1e9))
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="odom")
    q = ros2.message("geometry_msgs/msg/Quaternion", ros2.yaw_quaternion(pose.heading))
    point = T["geometry_msgs/msg/Point"](x=pose.x, y=pose.y, z=0.0)
    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return T["nav_msgs/msg/Odometry"](
        header=header,
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=point, orientation=q),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
            covariance=np.zeros(36),
        ),
    )


def _robot_path(n: int = 26, seconds: float = 2.5) -> list[tuple[float, Pose]]:
    # From behind the near pole (the far one hidden) to 0.25 m aside, turned to both.
    return [
        (seconds * k / (n - 1), Pose(0.1 + 0.2 * f, 0.5 - 0.25 * f, 0.47 * f))
        for k in range(n)
        for f in [k / (n - 1)]
    ]


def _robot_bag(tmp_path: Path, mount: Pose | None = None) -> tuple[Path, Path]:
    """A robot's bag (/odom, the same path as TF of base_link, a /chatter) and a scene."""
    bag = tmp_path / "robot"
    m = mount or Pose()
    with Writer(bag, version=8) as w:
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=TS)
        tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=TS)
        chatter = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS)
        for t, bar in _robot_path():
            # The robot's base, so that the bar sits on the path once mounted.
            inv = m.inverse()
            base = bar.compose(inv.x, inv.y, inv.heading)
            ns = round(t * 1e9)
            w.write(odom, ns, TS.serialize_cdr(_odometry(t, base), "nav_msgs/msg/Odometry"))
            msg = ros2.message(
                "tf2_msgs/msg/TFMessage",
                {"transforms": [ros2.transform(t, "odom", "base_link", base)]},
            )
            w.write(tf, ns, TS.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
            hello = T["std_msgs/msg/String"](data="hello")
            w.write(chatter, ns, TS.serialize_cdr(hello, "std_msgs/msg/String"))
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"cylinders": [[x, y, 0.0125] for x, y in POLES]}))
    return bag, scene


def _cli(args: list[str], capsys) -> tuple[int, str, str]:
    from sonar_env.cli import main

    code = main(["replay-path", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _pole_cells(grid) -> list[bool]:
    g = np.asarray(grid.data, dtype=np.int8).reshape(grid.info.height, grid.info.width)
    res, o = grid.info.resolution, grid.info.origin.position
    found = []
    for px, py in POLES:
        i, j = int((py - o.y) / res), int((px - o.x) / res)
        found.append(bool((g[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2] > 50).any()))
    return found


def test_read_path_gives_the_same_poses_from_odometry_and_from_tf(tmp_path):
    bag, _ = _robot_bag(tmp_path)
    odom = ros2.read_path(bag, "/odom")
    tf = ros2.read_path(bag, "/tf", tf_frame="base_link")
    assert len(odom) == len(tf) == 26
    for (ta, a), (tb, b), (t, p) in zip(odom, tf, _robot_path(), strict=True):
        assert ta == tb == pytest.approx(t, abs=1e-9)
        np.testing.assert_allclose(a.as_array(), p.as_array(), atol=1e-12)
        np.testing.assert_allclose(b.as_array(), p.as_array(), atol=1e-12)


def test_replay_path_maps_both_poles_the_hidden_one_too(tmp_path, capsys):
    bag, scene = _robot_bag(tmp_path)
    out = tmp_path / "out"
    code, stdout, err = _cli(
        ["--bag", str(bag), "--odom-topic", "/odom", "--scene", str(scene), "--out", str(out)],
        capsys,
    )
    assert code == 0, err
    assert (out / "map.png").stat().st_size > 10_000
    got = _messages(out / "bag")
    maps = [m for _, m in got["/map"]]
    assert len(maps) == len(got["/tf"]) == len(got["/sonar/detections"]) >= 10
    assert _pole_cells(maps[-1]) == [True, True]
    # From the start the far pole hides behind the near one: the first map has only one.
    assert _pole_cells(maps[0]) == [True, False]
    assert "poles resolved 2/2" in stdout
    # Stamped on the input bag's clock: the first reading one capture's latency after 0.
    first = got["/map"][0][0] * 1e-9
    assert 0.1 < first < 0.3 and got["/map"][-1][0] * 1e-9 <= 2.5 + 0.3


def test_replay_path_reads_tf_with_a_mounted_bar(tmp_path, capsys):
    mount = Pose(0.1, 0.02, 0.05)
    bag, scene = _robot_bag(tmp_path, mount)
    args = ["--bag", str(bag), "--odom-topic", "/tf", "--tf-frame", "base_link"]
    args += ["--mount", "0.1,0.02,0.05", "--scene", str(scene), "--out", str(tmp_path / "o")]
    code, _, err = _cli(args, capsys)
    assert code == 0, err
    got = _messages(tmp_path / "o" / "bag")
    assert _pole_cells(got["/map"][-1][1]) == [True, True]
    # The bar's TF stays on the path the base poses and the mount put it on: the straight
    # line from (0.1, 0.5) to (0.3, 0.25) (the mount is undone when the bag is made).
    a, d = np.array([0.1, 0.5]), np.array([0.2, -0.25]) / math.hypot(0.2, 0.25)
    for _, tf in got["/tf"]:
        bar = {x.child_frame_id: _pose(x.transform) for x in tf.transforms}["sonar_bar"]
        off = np.array([bar.x, bar.y]) - a
        assert abs(off[0] * d[1] - off[1] * d[0]) < 1e-3
        assert 0.0 <= bar.heading <= 0.47


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--odom-topic", "/nope"], "has no topic /nope"),
        (["--odom-topic", "/chatter"], "is std_msgs/msg/String, which holds no pose"),
        (["--odom-topic", "/tf"], "name the robot's frame with --tf-frame"),
        (["--odom-topic", "/odom", "--margin", "0.2"], "the path leaves the scene"),
    ],
)
def test_replay_path_errors_are_one_line_naming_the_bags_topics(tmp_path, capsys, args, message):
    bag, scene = _robot_bag(tmp_path)
    out = tmp_path / "out"
    code, _, err = _cli(
        ["--bag", str(bag), "--scene", str(scene), "--out", str(out), *args], capsys
    )
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert message in err
    for topic in ("/odom (nav_msgs/msg/Odometry)", "/tf (tf2_msgs/msg/TFMessage)", "/chatter"):
        assert topic in err
    assert not out.exists()  # nothing written


# ---------------------------------------------------------------- sonar-env record --rosbag
@pytest.mark.parametrize("mode", ["poses", "policy"])
def test_record_rosbag_is_on_the_boards_clock_and_holds_every_capture(tmp_path, capsys, mode):
    from sonar_env.backends.recording import read_recording
    from sonar_env.board.emulator import BoardEmulator, EmulatedBoard
    from sonar_env.cli import main

    if mode == "poses":
        grid = tmp_path / "poses.json"
        grid.write_text(json.dumps([[0.0, 0.0, 0.0], [0.05, 0.0, 10.0], [0.05, 0.05, -10.0]]))
        what = ["--poses", str(grid)]
    else:
        what = ["--policy", "heuristic", "--episodes", "1", "--seed", "3"]
    emu = BoardEmulator(EmulatedBoard(seed=0))
    emu.start()
    try:
        h5, bag = tmp_path / "run.h5", tmp_path / "bag"
        args = ["record", "--port", emu.port, "--out", str(h5), "--rosbag", str(bag), *what]
        code = main([*args, "--no-progress"])
    finally:
        emu.stop()
    assert code == 0, capsys.readouterr().err
    rec = read_recording(h5)
    got = _messages(bag)
    n = len(rec)
    assert n >= 3
    assert {topic: len(v) for topic, v in got.items()} == {topic: n for topic in ros2.TOPICS}
    # Stamped with each capture's board timestamp; the raw capture is the recorded one.
    stamps = [t * 1e-9 for t, _ in got["/sonar/capture"]]
    np.testing.assert_allclose(stamps, [r.wall_time_s for r in rec], atol=1e-6)
    last = got["/sonar/capture"][-1][1]
    np.testing.assert_array_equal(
        np.asarray(last.data).reshape(4, 4, 1024), rec[n - 1].echoes.astype(np.float32)
    )
    # The emulator's poles (its default scene, 0.6 m ahead) reach the map.
    assert (got["/map"][-1][1].data > 50).any()


def test_replay_path_refuses_what_is_not_a_bag_in_one_line(tmp_path, capsys):
    _, scene = _robot_bag(tmp_path)
    for bag in (tmp_path / "nothere", scene):
        args = ["--bag", str(bag), "--odom-topic", "/odom", "--scene", str(scene)]
        code, _, err = _cli([*args, "--out", str(tmp_path / "out")], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1
        assert "is not a ROS 2 bag that rosbags reads" in err
