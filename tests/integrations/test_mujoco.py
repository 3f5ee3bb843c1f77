"""The sonar in a MuJoCo sim loop: world from MJCF, the board's clock, the OccupancyGrid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from recon import RoiGrid
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap, WorldGrid
from sonar_env.scene import Scene, Wall
from sonar_env.tasks import V1_ROI


def _mujoco():  # the tests below need the .[mujoco] extra; the grid test does not
    return pytest.importorskip("mujoco")


POLES = [(0.62, 0.03), (0.70, -0.05), (0.55, -0.10)]


def _bar_xml(poles, *, mocap: bool = False, extra: str = "") -> str:
    geoms = "".join(
        f'<geom name="p{i}" type="cylinder" size="0.0125 0.15" pos="{x} {y} 0.15"/>'
        for i, (x, y) in enumerate(poles)
    )
    joints = (
        ""
        if mocap
        else '<joint type="slide" axis="1 0 0"/><joint type="slide" axis="0 1 0"/>'
        '<joint type="hinge" axis="0 0 1"/>'
    )
    return f"""<mujoco><worldbody>
      <geom type="plane" size="1.5 1 0.1" pos="0.5 0 0"/>{geoms}{extra}
      <body name="bar" pos="0 0 0.2" {'mocap="true"' if mocap else ""}>{joints}
        <geom type="box" size="0.02 0.06 0.01" mass="0.5" contype="0" conaffinity="0"/>
        <site name="sonar_bar"/>
      </body></worldbody></mujoco>"""


# ---------------------------------------------------------------- OccupancyGrid (no MuJoCo)
def test_occupancy_grid_matches_a_hand_made_layout():
    # 4 x 3 cells of 0.5 m from (1, 2): cell (ix, iy) is data[iy * 4 + ix], as in ROS.
    m = OccupancyMap(WorldGrid(2.0, 1.5, 0.5, (1.0, 2.0)), RoiGrid(2, 2, 0.5, (1.0, 0.0)))
    m.log_odds[0, 3] = 6.0  # x = 2.5..3.0, y = 2.0..2.5: the last cell of the first row
    m.log_odds[2, 0] = -6.0  # the first cell of the last row
    m.views[0, 3] = m.views[2, 0] = m.views[1, 1] = 1  # (1, 1) seen, log-odds 0: 50 %
    grid = m.to_occupancy_grid(frame_id="odom", stamp=1.5)
    u = -1
    expected = np.array([u, u, u, 100, u, 50, u, u, 0, u, u, u], dtype=np.int8)
    np.testing.assert_array_equal(grid["data"], expected)
    assert grid["data"].dtype == np.int8
    info = grid["info"]
    assert (info["width"], info["height"], info["resolution"]) == (4, 3, 0.5)
    assert info["origin"]["position"] == {"x": 1.0, "y": 2.0, "z": 0.0}
    assert info["origin"]["orientation"]["w"] == 1.0
    assert grid["header"] == {"stamp": {"sec": 1, "nanosec": 500_000_000}, "frame_id": "odom"}
    assert info["map_load_time"] == grid["header"]["stamp"]


def test_occupancy_grid_flat_keys_still_read_with_a_deprecation_warning():
    m = OccupancyMap(WorldGrid(2.0, 1.5, 0.5, (1.0, 2.0)), RoiGrid(2, 2, 0.5, (1.0, 0.0)))
    grid = m.to_occupancy_grid(frame_id="odom", stamp=1.5)
    old = {
        "frame_id": "odom",
        "stamp": 1.5,  # float seconds, as the flat grid had it
        "resolution": 0.5,
        "width": 4,
        "height": 3,
        "origin": grid["info"]["origin"],
    }
    for key, value in old.items():
        with pytest.warns(DeprecationWarning, match=rf"\['{key}'\] is deprecated"):
            assert grid[key] == value
        with pytest.warns(DeprecationWarning):
            assert grid.get(key) == value
        assert key in grid  # still listed, after the message's fields
    assert list(grid)[:3] == ["header", "info", "data"]
    assert list(grid.message()) == ["header", "info", "data"]
    assert grid.get("nope", 7) == 7
    with pytest.raises(KeyError):
        grid["nope"]


def test_occupancy_grid_cell_of_a_fused_pole_is_where_ros_puts_it():
    m = OccupancyMap(WorldGrid(1.0, 1.0, 0.025), RoiGrid(5, 5, 0.025, (0.6, 0.0)))
    detected = np.zeros(25, dtype=bool)
    detected[12] = True  # the ROI's centre cell, 0.6 m ahead
    pose = Pose(0.1, 0.3, 0.0)
    for _ in range(3):
        m.fuse(pose, detected)
    grid = m.to_occupancy_grid()
    info = grid["info"]
    k = int(np.argmax(grid["data"]))
    ix, iy = k % info["width"], k // info["width"]
    x = info["origin"]["position"]["x"] + (ix + 0.5) * info["resolution"]
    y = info["origin"]["position"]["y"] + (iy + 0.5) * info["resolution"]
    assert math.hypot(x - 0.7, y - 0.3) < 0.025
    assert grid["data"][k] == round(100 / (1 + math.exp(-3.0)))


# ---------------------------------------------------------------- MJCF <-> Scene
def test_scene_round_trips_through_mjcf():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import mjcf_to_scene, scene_to_mjcf

    scene = Scene(
        [(0.5, 0.2, 0.0125), (0.9, -0.3, 0.02)],
        walls=[Wall((0.0, 1.0), (2.0, 1.0)), Wall((1.5, -1.0), (2.0, 0.2))],
    )
    model = mujoco.MjModel.from_xml_string(scene_to_mjcf(scene))
    back = mjcf_to_scene(model)
    assert len(back.cylinders) == 2 and len(back.walls) == 2
    for a, b in zip(scene.cylinders, back.cylinders, strict=True):
        assert (a.x, a.y, a.radius) == pytest.approx((b.x, b.y, b.radius), abs=1e-12)
    for a, b in zip(scene.walls, back.walls, strict=True):
        assert (*a.start, *a.end) == pytest.approx((*b.start, *b.end), abs=1e-12)


def test_mjcf_reader_sorts_geoms_by_kind():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import mjcf_to_scene, scene_to_mjcf

    xml = scene_to_mjcf(Scene([(0.5, 0.0)]), boxes=[(1.0, 1.0, 1.2, 1.4)])
    extra = (
        '<geom type="cylinder" size="0.02 0.1" pos="0.3 0.3 0.2" euler="1.57 0 0"/>'  # lying
        '<geom type="cylinder" size="0.02 0.02" pos="0.3 -0.3 0.9"/>'  # above the bar
        '<geom type="sphere" size="0.05" pos="0.6 0.6 0.2"/>'
    )
    model = mujoco.MjModel.from_xml_string(xml.replace("</worldbody>", extra + "</worldbody>"))
    with pytest.warns(UserWarning, match="tilted"):
        scene = mjcf_to_scene(model)
    assert [(c.x, c.y) for c in scene.cylinders] == [(0.5, 0.0)]
    corners = {p for w in scene.walls for p in (w.start, w.end)}
    assert len(scene.walls) == 4  # the box's four faces
    assert {(round(x, 9), round(y, 9)) for x, y in corners} == {
        (1.0, 1.0),
        (1.2, 1.0),
        (1.2, 1.4),
        (1.0, 1.4),
    }


# ---------------------------------------------------------------- the sensor
def test_poles_in_an_mjcf_reach_the_map_within_the_task_tolerance():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import MujocoSonar

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES))
    data = mujoco.MjData(model)
    sonar = MujocoSonar(model, data)
    assert sonar.geoms.poles == (1, 2, 3)  # the bar's own box is not an obstacle
    readings = []
    for _ in range(int(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        r = sonar.update(data)
        if r is not None:
            readings.append(r)
    assert len(readings) == 7  # a reading every 0.140 s at the default ROI: see SensorTiming
    score = sonar.score(data, tolerance=0.03)
    assert score.resolved.all() and score.false_positives == 0
    # Readings carry their detections in the world frame.
    pts = readings[-1].points
    assert min(math.dist(p, POLES[0]) for p in pts) < 0.02


def test_each_shot_is_simulated_from_the_pose_at_its_time():
    mujoco = _mujoco()
    from sonar_env.acoustics import Rig
    from sonar_env.integrations.mujoco import MujocoSonar, SensorTiming

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES, mocap=True))
    data = mujoco.MjData(model)
    rig = Rig.paper(noise_lsb=0.0)  # noise-free: rows compare exactly
    timing = SensorTiming()
    sonar = MujocoSonar(model, data, rig=rig, timing=timing)
    dt, speed = 0.003, 2.0  # a fast bar (2 m/s along x), steps that fall between shots
    reading, k = None, 0
    while reading is None:
        data.time = k * dt
        data.mocap_pos[0] = (speed * data.time, 0.0, 0.2)
        mujoco.mj_forward(model, data)
        reading = sonar.update(data)
        k += 1
    assert np.diff(reading.shot_times) == pytest.approx([timing.listen_s] * 3)
    xs = [p.x for p in reading.shot_poses]
    assert xs == pytest.approx([speed * t for t in reading.shot_times], abs=1e-12)
    assert reading.pose.x == pytest.approx(np.mean(xs))
    assert reading.stamp == pytest.approx(reading.shot_times[0] + sonar.latency)
    sim, scene = sonar.backend.simulator, Scene(POLES)
    echoes = reading.acquisition.echoes
    for shot, pose in enumerate(reading.shot_poses):
        np.testing.assert_array_equal(echoes[shot], sim.acquire(scene, pose)[shot])
    # The pose at the end of the capture would give other echoes: the timing matters.
    end = Pose(speed * reading.stamp, 0.0, 0.0)
    assert not np.array_equal(echoes[0], sim.acquire(scene, end)[0])


def test_sensor_timing_is_the_board_link_arithmetic():
    _mujoco()
    from sonar_env.integrations.mujoco import SensorTiming

    full = SensorTiming(window="full")
    assert full.transfer_s(16 * 1024) == pytest.approx(32768 * 10 / 921_600)  # 0.356 s
    with pytest.raises(ValueError, match="window"):
        SensorTiming(window="some")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="baud"):
        SensorTiming(baud=0)


def test_full_window_slows_the_readings_and_triggered_mode_waits():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import MujocoSonar, SensorTiming

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES))
    data = mujoco.MjData(model)
    gated = MujocoSonar(model, data)
    deep = MujocoSonar(model, data, roi=V1_ROI)
    full = MujocoSonar(model, data, timing=SensorTiming(window="full"))
    # The default ROI's gate is samples 560-903, the v1 ROI's 424-1023 (to the record's end).
    assert gated.period == pytest.approx(4 * 5.12e-3 + 16 * 344 * 2 * 10 / 921_600)
    assert deep.period == pytest.approx(4 * 5.12e-3 + 16 * 600 * 2 * 10 / 921_600)
    assert full.period == pytest.approx(4 * 5.12e-3 + 32768 * 10 / 921_600)
    once = MujocoSonar(model, data, continuous=False)
    stamps = []
    for step in range(int(1.0 / model.opt.timestep)):
        if step == 100:
            once.trigger()
        mujoco.mj_step(model, data)
        r = once.update(data)
        if r is not None:
            stamps.append(r.stamp)
    assert len(stamps) == 1 and stamps[0] == pytest.approx(0.202 + once.latency, abs=1e-9)


def test_unknown_site_is_a_clear_error():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import MujocoSonar

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES))
    with pytest.raises(ValueError, match="sonar_bar"):
        MujocoSonar(model, mujoco.MjData(model), site="bar_site")


# ---------------------------------------------------------------- robot and env
def test_diff_drive_reaches_a_v1_target_on_odometry():
    mujoco = _mujoco()
    from sonar_env.integrations.diff_drive import DiffDrive, diff_drive_mjcf
    from sonar_env.integrations.mujoco import scene_to_mjcf
    from sonar_env.robot import Command, target_pose

    body, actuators = diff_drive_mjcf(Pose(0.5, 1.0, 0.3))
    xml = scene_to_mjcf(Scene(), floor=WorldGrid(3.0, 2.0), bodies=body, actuators=actuators)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    robot = DiffDrive(model, data)
    robot.settle(data, 0.2)
    for action in (Command.FORWARD, Command.ORBIT_LEFT_MID, Command.RIGHT):
        target = target_pose(robot.odometry, action)
        assert robot.drive_to(data, target)
        truth = robot.true_pose(data)
        assert math.hypot(truth.x - target.x, truth.y - target.y) < 0.015
        assert abs(truth.heading - target.heading) < math.radians(1.5)


def test_mujoco_env_passes_check_env_and_is_seeded():
    _mujoco()
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import sonar_env  # noqa: F401  (registers the envs)

    env = gym.make("sonar_env/SonarMappingMujoco-v1", task="cluster")
    check_env(env.unwrapped, skip_render_check=True)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=3)
        for a in (11, 2):
            obs, _, _, _, info = env.step(a)
        runs.append((obs, info))
    for key in obs:
        np.testing.assert_array_equal(runs[0][0][key], runs[1][0][key])
    assert runs[0][1]["sim_time"] == runs[1][1]["sim_time"] > 0
    assert runs[0][1]["pose_error"] < 0.02
    with pytest.raises(ValueError, match="backend"):
        gym.make("sonar_env/SonarMappingMujoco-v1", backend=object())


def test_mujoco_env_aligns_its_odometry_with_the_narrowest_prior():
    _mujoco()
    import gymnasium as gym

    import sonar_env  # noqa: F401  (registers the envs)

    env = gym.make("sonar_env/SonarMappingMujoco-v1", task="cluster", align_odometry=True)
    env.reset(seed=3)
    u = env.unwrapped
    assert u._alignment == u.alignment.for_odometry(0.0, 0.0)
    for a in (11, 11, 2):
        _, _, _, _, info = env.step(a)
    assert info["pose_error"] < 0.02
    # The aligned pose is the odometry's new origin: the two agree after each reading.
    assert u.pose == u.drive.odometry


def test_mcap_log_holds_foxglove_messages_that_decode_back():
    mujoco = _mujoco()
    pytest.importorskip("mcap")
    import base64
    import io
    import json

    from mcap.reader import make_reader

    from sonar_env.integrations.mcap import McapLog
    from sonar_env.integrations.mujoco import MujocoSonar

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES))
    data = mujoco.MjData(model)
    sonar = MujocoSonar(model, data)
    buffer = io.BytesIO()
    log = McapLog(buffer)
    readings = []
    for _ in range(int(0.5 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        r = sonar.update(data)
        if r is not None:
            readings.append(r)
            log.reading(r)
            log.grid(sonar.map, r.stamp)
    log.close()
    buffer.seek(0)
    got: dict[str, list] = {}
    for schema, channel, message in make_reader(buffer).iter_messages():
        got.setdefault(channel.topic, []).append((schema.name, json.loads(message.data)))
    n = len(readings)  # 3 in 0.5 s at the default ROI (one every 0.140 s)
    assert n == 3
    assert {t: len(v) for t, v in got.items()} == {
        "/tf": n,
        "/sonar/pose": n,
        "/sonar/detections": n,
        "/map": n,
    }
    name, cloud = got["/sonar/detections"][-1]
    assert name == "foxglove.PointCloud" and cloud["point_stride"] == 12
    xyz = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3)
    np.testing.assert_allclose(xyz[:, :2], readings[-1].points, atol=1e-6)
    name, grid = got["/map"][-1]
    cells = np.frombuffer(base64.b64decode(grid["data"]), dtype=np.int8)
    np.testing.assert_array_equal(cells, sonar.map.to_occupancy_grid()["data"])
    assert grid["column_count"] == sonar.map.world.shape[1] and name == "foxglove.Grid"


def test_bumper_stops_a_move_into_a_wall_and_backs_off():
    mujoco = _mujoco()
    from sonar_env.integrations.diff_drive import DiffDrive, diff_drive_mjcf
    from sonar_env.integrations.mujoco import scene_to_mjcf

    body, actuators = diff_drive_mjcf(Pose(0.5, 1.0, 0.0))
    wall = Scene(walls=[Wall((0.60, 0.5), (0.60, 1.5))])  # its face 5 mm short of the target
    xml = scene_to_mjcf(wall, floor=WorldGrid(3.0, 2.0), bodies=body, actuators=actuators)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    robot = DiffDrive(model, data)
    robot.settle(data, 0.2)
    assert not robot.drive_to(data, Pose(0.6, 1.0, 0.0))
    assert not robot.bumped(data)  # backed off: the next move starts free
    truth = robot.true_pose(data)
    assert truth.x < 0.58
    assert math.hypot(truth.x - robot.odometry.x, truth.y - robot.odometry.y) < 0.01


def test_only_the_faces_of_a_box_that_look_at_the_bar_echo():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import MujocoSonar

    box = '<geom name="box" type="box" size="0.1 0.2 0.15" pos="0.7 0 0.15"/>'
    model = mujoco.MjModel.from_xml_string(_bar_xml([], extra=box))
    sonar = MujocoSonar(model, mujoco.MjData(model))
    assert sonar.geoms.boxes == (1,) and sonar.geoms.poles == ()
    ahead = sonar._scene(sonar._obstacles, Pose(0.0, 0.0, 0.0)).walls
    assert [(w.start[0], w.end[0]) for w in ahead] == [(pytest.approx(0.6),) * 2]
    corner = sonar._scene(sonar._obstacles, Pose(0.3, 0.5, -1.0)).walls
    assert len(corner) == 2  # the near face and the side face


def test_roi_picks_the_field_of_view_and_conflicts_with_a_given_matrix():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import DEFAULT_ROI, MujocoSonar
    from sonar_env.sensing.model import default_sensing_matrix

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES))
    data = mujoco.MjData(model)
    assert MujocoSonar(model, data).sensor.sensing_matrix.grid == DEFAULT_ROI
    assert MujocoSonar(model, data, roi=V1_ROI).sensor.sensing_matrix.grid == V1_ROI
    sonar = MujocoSonar(model, data)
    H = default_sensing_matrix(V1_ROI, sonar.rig, sonar.medium)
    with pytest.raises(ValueError, match="not both"):
        MujocoSonar(model, data, sensing_matrix=H, roi=V1_ROI)


def _run_static(sonar, model, data, seconds, odometry=None):
    """Step a static bar for ``seconds``; ``odometry(truth, t)`` gives update's odometry."""
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import site_pose

    readings = []
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        truth = site_pose(data, sonar.site_id)
        odo = None if odometry is None else odometry(truth, float(data.time))
        r = sonar.update(data, odometry=odo)
        if r is not None:
            readings.append(r)
    return readings


def test_fuse_at_truth_is_the_default_and_odometry_only_reports():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import MujocoSonar

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES, mocap=True))
    plain = MujocoSonar(model, mujoco.MjData(model))
    told = MujocoSonar(model, mujoco.MjData(model))
    assert plain.fuse_at == "truth"
    a = _run_static(plain, model, mujoco.MjData(model), 0.5)
    drift = Pose(0.01, -0.01, 0.02)
    b = _run_static(told, model, mujoco.MjData(model), 0.5, lambda p, t: drift)
    np.testing.assert_array_equal(plain.map.log_odds, told.map.log_odds)
    for ra, rb in zip(a, b, strict=True):
        assert ra.pose == rb.pose == ra.true_pose and ra.odometry is None
        assert rb.odometry is not None
        assert rb.odometry.as_array() == pytest.approx(drift.as_array())


def test_fuse_at_estimate_corrects_a_jump_of_the_odometry_and_keeps_the_correction():
    mujoco = _mujoco()
    from sonar_env.integrations.mujoco import MujocoSonar

    model = mujoco.MjModel.from_xml_string(_bar_xml(POLES, mocap=True))
    data = mujoco.MjData(model)
    with pytest.raises(ValueError, match="'truth' or 'estimate'"):
        MujocoSonar(model, data, fuse_at="odometry")  # type: ignore[arg-type]
    sonar = MujocoSonar(model, data, fuse_at="estimate")
    with pytest.raises(ValueError, match=r"update\(data, odometry=\.\.\.\)"):
        sonar.update(data)
    # Exact odometry for a second, then a slip of 4 mm, -2 mm and 0.6 degrees.
    slip = Pose(0.004, -0.002, math.radians(0.6))

    def odometry(truth: Pose, t: float) -> Pose:
        return truth if t < 1.0 else slip.compose(truth.x, truth.y, truth.heading)

    readings = _run_static(sonar, model, data, 2.0, odometry)
    before = [r for r in readings if r.shot_times[-1] < 1.0]
    after = [r for r in readings if r.shot_times[0] >= 1.0]  # the one astride left out
    assert len(before) >= 6 and len(after) >= 5
    for r in before:  # nothing to correct: the estimate is the odometry, the truth
        assert r.pose.as_array() == pytest.approx(r.true_pose.as_array(), abs=1e-12)

    def error(p: Pose, truth: Pose) -> tuple[float, float]:
        return math.hypot(p.x - truth.x, p.y - truth.y), abs(p.heading - truth.heading)

    for r in after:
        moved, turned = error(r.pose, r.true_pose)
        odo_moved, odo_turned = error(r.odometry, r.true_pose)
        assert moved < 0.8 * odo_moved and turned < 0.5 * odo_turned
        # Fused where it is believed: the reading's world points are at the estimate.
        np.testing.assert_allclose(
            r.points, r.pose.to_world(sonar.sensor.sensing_matrix.grid.centers[r.detected])
        )
    # The correction is the world -> odom transform, kept from reading to reading.
    c = sonar.odom_correction
    np.testing.assert_allclose(
        c.compose(
            after[-1].odometry.x, after[-1].odometry.y, after[-1].odometry.heading
        ).as_array(),
        after[-1].pose.as_array(),
        atol=1e-12,
    )
    score = sonar.score(data, tolerance=0.03)
    assert score.resolved.all() and score.false_positives == 0
