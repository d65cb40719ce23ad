"""Robot: the Jackal URDF, any-URDF loading, skid-steer driving, wheel odometry and IMU.

Everything physical runs in a real PyBullet DIRECT client on pybullet_data's plane at the
run's physics step (0.005 s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from usar_swarm.base.config.loader import ROBOT_MODELS, load_robot_model
from usar_swarm.base.config.models import ImuConfig, OdomConfig, RobotModelConfig
from usar_swarm.base.geometry import rpy_matrix
from world_server.robot import (
    CommandShaper,
    ImuModel,
    Robot,
    RobotModelError,
    SkidSteerKinematics,
    WheelOdometry,
    contacts,
    resolve_urdf,
)

DT = 0.005


@pytest.fixture
def world() -> Iterator[tuple[int, int]]:
    """(client id, ground body id): a headless physics client with a flat plane."""
    client = p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setTimeStep(DT, physicsClientId=client)
    ground = p.loadURDF("plane.urdf", physicsClientId=client)
    try:
        yield client, ground
    finally:
        p.disconnect(client)


@pytest.fixture(scope="module")
def jackal() -> RobotModelConfig:
    return load_robot_model("jackal", base=ROBOT_MODELS)


@pytest.fixture(scope="module")
def husky() -> RobotModelConfig:
    return load_robot_model("husky", base=ROBOT_MODELS)


def settle(robot: Robot, seconds: float = 0.3) -> None:
    """Let a freshly spawned robot drop onto the ground with no command (time before 0)."""
    for _ in range(int(seconds / DT)):
        robot.step(DT, -1.0)
        p.stepSimulation(physicsClientId=robot.client_id)


def drive(
    robot: Robot,
    command: Callable[[float], tuple[float, float]] | tuple[float, float],
    seconds: float,
    *,
    on_step: Callable[[float], None] | None = None,
) -> None:
    """Send ``command`` (fixed or a function of time) every step for ``seconds``."""
    for k in range(int(round(seconds / DT))):
        now = k * DT
        v, w = command(now) if callable(command) else command
        robot.set_command(v, w, now)
        robot.step(DT, now)
        p.stepSimulation(physicsClientId=robot.client_id)
        if on_step is not None:
            on_step(now)


def in_start_frame(start: tuple[float, ...], pose: tuple[float, ...]) -> tuple[float, float, float]:
    """(x, y, yaw) of ``pose`` relative to the planar ``start`` pose."""
    c, s = math.cos(start[5]), math.sin(start[5])
    dx, dy = pose[0] - start[0], pose[1] - start[1]
    return c * dx + s * dy, -s * dx + c * dy, math.remainder(pose[5] - start[5], math.tau)


# --------------------------------------------------------------------------- loading


def test_jackal_joints_links_and_mounts(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=1.0, y=-2.0, yaw=0.8)
    assert len(robot.left_joints) == 2 and len(robot.right_joints) == 2
    for link in ("velodyne", "zed2", "zed2_left_camera", "imu_link"):
        assert link in robot.links
    np.testing.assert_allclose(robot.mount(jackal.lidar_link), (0.12, 0, 0.05, 0, 0, 0), atol=1e-3)
    np.testing.assert_allclose(robot.mount("zed2"), (0.25, 0, 0.132, 0, 0, 0), atol=1e-3)
    # The camera link is the left optical centre: half the stereo baseline to +y
    np.testing.assert_allclose(
        robot.mount(jackal.camera_link), (0.25, 0.06, 0.132, 0, 0, 0), atol=1e-3
    )
    # World link pose = base pose composed with the mount
    x, y, z, roll, pitch, yaw = robot.pose()
    base_rot = rpy_matrix(roll, pitch, yaw)
    pos, rot = robot.link_pose("velodyne")
    np.testing.assert_allclose(pos, np.array([x, y, z]) + base_rot @ [0.12, 0, 0.05], atol=1e-6)
    np.testing.assert_allclose(rot, base_rot, atol=1e-6)
    np.testing.assert_allclose(robot.rotation(), base_rot, atol=1e-9)
    np.testing.assert_allclose((x, y, yaw), (1.0, -2.0, 0.8), atol=1e-6)


def test_jackal_mass_and_dimensions_at_rest(world, jackal):
    client, ground = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0)
    assert robot.total_mass() == pytest.approx(jackal.mass_kg, abs=1e-6)
    assert jackal.mass_kg == pytest.approx(17.0)
    settle(robot, 1.0)
    # Base origin is at axle height: one wheel radius above the ground, level
    x, y, z, roll, pitch, _ = robot.pose()
    assert z == pytest.approx(jackal.wheel_radius_m, abs=3e-3)
    assert abs(roll) < 1e-3 and abs(pitch) < 1e-3
    # Only the four wheels touch the ground; the chassis is well clear
    touching = {pt[3] for pt in p.getContactPoints(robot.body_id, ground, physicsClientId=client)}
    assert touching == set(robot.left_joints + robot.right_joints)
    gap = p.getClosestPoints(robot.body_id, ground, 1.0, linkIndexA=-1, physicsClientId=client)
    assert min(pt[8] for pt in gap) > 0.03
    # Collision envelope matches the datasheet within Bullet's margins
    lo, hi = robot.aabb()
    size = hi - lo
    assert size[0] == pytest.approx(jackal.length_m, abs=0.01)
    assert size[1] == pytest.approx(jackal.width_m, abs=0.01)
    assert size[2] == pytest.approx(jackal.height_m, abs=0.01)
    assert lo[2] == pytest.approx(0.0, abs=5e-3)


def test_unknown_joint_gives_clear_error_and_leaves_no_body(world, jackal):
    client, _ = world
    bodies = p.getNumBodies(physicsClientId=client)
    bad = jackal.model_copy(update={"left_wheels": ["front_left_whel", "rear_left_wheel"]})
    with pytest.raises(
        RobotModelError,
        match=r"jackal\.urdf: joint 'front_left_whel' not found \(did you mean 'front_left_wheel'"
        r"\?\); available joints: front_left_wheel, rear_left_wheel, ",
    ):
        Robot.spawn(client, bad, name="r1", x=0, y=0, yaw=0)
    assert p.getNumBodies(physicsClientId=client) == bodies


def test_fixed_joint_cannot_drive(world, jackal):
    client, _ = world
    bad = jackal.model_copy(update={"right_wheels": ["velodyne_joint"]})
    with pytest.raises(RobotModelError, match=r"drive joint 'velodyne_joint' must be continuous"):
        Robot.spawn(client, bad, name="r1", x=0, y=0, yaw=0)


def test_unknown_link_gives_clear_error(world, jackal):
    client, _ = world
    bad = jackal.model_copy(update={"lidar_link": "lidar_top"})
    with pytest.raises(RobotModelError, match=r"link 'lidar_top' not found; available links: "):
        Robot.spawn(client, bad, name="r1", x=0, y=0, yaw=0)
    robot = Robot.spawn(client, jackal, name="r1", x=0, y=0, yaw=0)
    with pytest.raises(RobotModelError, match=r"link 'velodine' not found \(did you mean"):
        robot.mount("velodine")


def test_resolve_urdf_prefix_and_missing_file(tmp_path: Path):
    assert (
        resolve_urdf("pybullet_data:husky/husky.urdf")
        == (Path(pybullet_data.getDataPath()) / "husky" / "husky.urdf").resolve()
    )
    with pytest.raises(RobotModelError, match=r"urdf: file not found: .*nothing\.urdf"):
        resolve_urdf(str(tmp_path / "nothing.urdf"))


# --------------------------------------------------------------------------- driving


def test_straight_drive_distance_and_heading(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.3)
    settle(robot)
    start = robot.pose()
    speeds: list[float] = []
    drive(robot, (1.0, 0.0), 4.0, on_step=lambda t: speeds.append(robot.planar_velocity()[0]))
    dx, dy, dyaw = in_start_frame(start, robot.pose())
    # 4 s at 1 m/s less the 0.5 s ramp at 2 m/s^2 (0.25 m)
    ramp_loss = 0.5 * 1.0**2 / jackal.max_accel_mps2
    assert dx == pytest.approx(4.0 - ramp_loss, abs=0.1)
    assert abs(dy) < 0.1
    assert abs(dyaw) < 0.02
    assert np.mean(speeds[-400:]) == pytest.approx(1.0, rel=0.03)


@pytest.mark.parametrize("yaw0", [0.0, math.pi / 4])
def test_turn_in_place(world, jackal, yaw0):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=yaw0)
    settle(robot)
    start = robot.pose()
    rates: list[float] = []
    drive(robot, (0.0, 1.0), 4.0, on_step=lambda t: rates.append(robot.planar_velocity()[1]))
    # Steady rate over the last 3 s (the ramp takes 1/6 s)
    assert np.mean(rates[-600:]) == pytest.approx(1.0, rel=0.1)
    # The turn centre wanders a little (a bounded orbit of a few cm), but the robot stays put
    dx, dy, _ = in_start_frame(start, robot.pose())
    assert math.hypot(dx, dy) < 0.2


def test_combined_command_tracks(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0)
    settle(robot)
    samples: list[tuple[float, float]] = []
    drive(robot, (1.0, 0.5), 6.0, on_step=lambda t: samples.append(robot.planar_velocity()))
    v, w = np.mean(samples[-800:], axis=0)
    assert v == pytest.approx(1.0, rel=0.05)
    assert w == pytest.approx(0.5, rel=0.1)


def test_acceleration_limit(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0)
    settle(robot)
    drive(robot, (jackal.max_speed_mps, 0.0), 0.2)
    v, _ = robot.planar_velocity()
    limit = jackal.max_accel_mps2 * 0.2
    assert v <= limit + 0.05
    assert v >= 0.7 * limit


def test_speed_is_clamped(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0)
    settle(robot)
    drive(robot, (10.0, 0.0), 2.5)
    assert robot.planar_velocity()[0] == pytest.approx(jackal.max_speed_mps, rel=0.03)


def test_watchdog_stops_the_robot(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0, watchdog_s=0.5)
    settle(robot)
    robot.set_command(1.0, 0.0, 0.0)  # one command, then silence
    speeds = []
    for k in range(int(2.0 / DT)):
        robot.step(DT, k * DT)
        p.stepSimulation(physicsClientId=client)
        speeds.append(robot.planar_velocity()[0])
    assert speeds[int(0.45 / DT)] > 0.8  # still obeying before the watchdog fires
    assert abs(speeds[-1]) < 0.02
    assert robot.shaper.stale(2.0)


def test_husky_from_pybullet_data_drives(world, husky):
    client, _ = world
    robot = Robot.spawn(client, husky, name="h1", x=0.0, y=0.0, yaw=0.0)
    assert robot.urdf_path.name == "husky.urdf"
    np.testing.assert_allclose(robot.mount(husky.lidar_link)[:3], (0.272, 0, 0.39), atol=1e-3)
    settle(robot)
    start = robot.pose()
    drive(robot, (0.8, 0.0), 4.0)
    dx, dy, dyaw = in_start_frame(start, robot.pose())
    assert dx == pytest.approx(0.8 * 4.0 - 0.5 * 0.8**2 / husky.max_accel_mps2, abs=0.15)
    assert abs(dy) < 0.1 and abs(dyaw) < 0.03
    rates: list[float] = []
    drive(robot, (0.0, 1.0), 3.0, on_step=lambda t: rates.append(robot.planar_velocity()[1]))
    assert np.mean(rates[-300:]) == pytest.approx(1.0, rel=0.15)


def test_contacts_report_touching_bodies(world, jackal):
    client, ground = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0)
    settle(robot)
    assert contacts(robot, exclude_body_ids=(ground,)) == []
    assert contacts(robot) == [ground]
    box = p.createMultiBody(
        baseMass=0,
        baseCollisionShapeIndex=p.createCollisionShape(
            p.GEOM_BOX, halfExtents=(0.1, 0.5, 0.3), physicsClientId=client
        ),
        basePosition=(0.6, 0.0, 0.3),
        physicsClientId=client,
    )
    drive(robot, (0.5, 0.0), 1.5)
    assert contacts(robot, exclude_body_ids=(ground,)) == [box]
    assert robot.contacts(exclude_body_ids=(ground,)) == [box]


# --------------------------------------------------------------------------- pure parts


def test_command_shaper_ramps_clamps_and_times_out():
    shaper = CommandShaper(
        max_speed_mps=2.0, max_yaw_rate_rps=4.0, max_accel_mps2=1.0,
        max_yaw_accel_rps2=2.0, watchdog_s=0.5,
    )  # fmt: skip
    assert shaper.step(0.1, 0.0) == (0.0, 0.0)  # no command yet
    shaper.set_command(5.0, -1.0, 0.0)
    v, w = shaper.step(0.1, 0.05)
    assert v == pytest.approx(0.1) and w == pytest.approx(-0.2)
    for k in range(40):
        v, w = shaper.step(0.1, 0.1 + k * 0.01)
    assert v == pytest.approx(2.0) and w == pytest.approx(-1.0)
    v, _ = shaper.step(0.1, 0.51)  # stale: decelerate toward zero
    assert v == pytest.approx(1.9)


def test_skid_steer_kinematics_round_trip():
    kin = SkidSteerKinematics(wheel_radius_m=0.1, effective_track_m=0.5)
    left, right = kin.wheel_speeds(1.0, 2.0)
    assert (left, right) == pytest.approx((5.0, 15.0))
    assert kin.body_twist(left, right) == pytest.approx((1.0, 2.0))


def test_odometry_integrates_a_circle_exactly_without_noise():
    kin = SkidSteerKinematics(wheel_radius_m=0.1, effective_track_m=0.5)
    odom = WheelOdometry(
        OdomConfig(slip_std=0.0, yaw_rate_noise_std_rps=0.0),
        kinematics=kin,
        rng=np.random.default_rng(0),
    )
    left, right = kin.wheel_speeds(1.0, 0.5)  # radius 2 m
    steps = 300
    for _ in range(steps):  # half a turn
        est = odom.update(left, right, math.pi / 0.5 / steps)
    assert (est.x, est.y) == pytest.approx((0.0, 4.0), abs=1e-3)
    assert abs(math.remainder(est.yaw - math.pi, math.tau)) < 1e-3
    assert (est.v, est.w) == pytest.approx((1.0, 0.5))
    x, y, yaw, v, w = est  # unpacks like the Odom message fields
    assert (x, v) == (est.x, est.v)


def test_odometry_noise_drifts_boundedly_and_is_seeded():
    kin = SkidSteerKinematics(wheel_radius_m=0.1, effective_track_m=0.5)

    def final(seed: int, seconds: float) -> np.ndarray:
        odom = WheelOdometry(OdomConfig(), kinematics=kin, rng=np.random.default_rng(seed))
        for _ in range(int(seconds / 0.02)):
            est = odom.update(10.0, 10.0, 0.02)  # 1 m/s straight
        return np.array([est.x - seconds, est.y, est.yaw])

    assert np.array_equal(final(3, 10.0), final(3, 10.0))
    errors = np.array([final(s, 10.0) for s in range(40)])
    spread = errors.std(axis=0)
    assert spread[0] > 0.02 and spread[1] > 0.01 and spread[2] > 0.005  # it does drift
    assert np.abs(errors[:, :2]).max() < 1.0  # but stays modest over 10 m
    longer = np.array([final(s, 40.0) for s in range(40)]).std(axis=0)
    assert longer[1] > 2 * spread[1]  # and grows with distance, as real odometry does


def test_odometry_tracks_ground_truth_in_physics(world, jackal):
    client, _ = world

    def run(config: OdomConfig, seed: int) -> tuple[float, float, np.ndarray]:
        robot = Robot.spawn(client, jackal, name=f"r{seed}", x=0.0, y=5.0 * seed, yaw=0.7)
        settle(robot)
        start = robot.pose()
        odom = WheelOdometry(config, jackal, rng=np.random.default_rng(seed))
        period = 4  # 50 Hz odometry at a 200 Hz physics step

        def update(now: float) -> None:
            if round(now / DT) % period == period - 1:
                odom.update(*robot.wheel_speeds(), period * DT)

        drive(robot, lambda t: (1.0, 0.3 * math.sin(0.5 * t)), 10.0, on_step=update)
        true = np.array(in_start_frame(start, robot.pose()))
        est = odom.estimate()
        robot.remove()
        err = np.array([est.x, est.y, est.yaw]) - true
        return float(np.hypot(*err[:2])), abs(math.remainder(err[2], math.tau)), true

    pos_err, yaw_err, true = run(OdomConfig(slip_std=0.0, yaw_rate_noise_std_rps=0.0), 1)
    assert np.hypot(*true[:2]) > 8.0  # it really drove
    assert pos_err < 0.3 and yaw_err < 0.05
    noisy = [run(OdomConfig(slip_std=0.05, yaw_rate_noise_std_rps=0.03), s) for s in (2, 3)]
    assert all(n[0] < 2.0 for n in noisy)
    assert max(abs(n[0] - pos_err) + abs(n[1] - yaw_err) for n in noisy) > 0.02


def test_imu_at_rest_reads_bias_and_gravity(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=1.0)
    settle(robot, 1.0)
    config = ImuConfig()
    imu = ImuModel(config, rng=np.random.default_rng(7))
    readings = []
    for _ in range(200):
        robot.step(DT, -1.0)
        p.stepSimulation(physicsClientId=client)
        readings.append(
            imu.measure(
                rotation=robot.rotation(),
                angular_velocity_world=robot.body_twist()[1],
                linear_acceleration_world=robot.linear_acceleration(),
            )
        )
    gyro = np.mean([r.gyro for r in readings], axis=0)
    accel = np.mean([r.accel for r in readings], axis=0)
    n = len(readings)
    np.testing.assert_allclose(gyro, imu.gyro_bias, atol=4 * config.gyro_noise_std_rps / n**0.5)
    np.testing.assert_allclose(accel, imu.accel_bias + [0, 0, 9.81], atol=0.02)
    assert np.std([r.gyro[2] for r in readings]) == pytest.approx(
        config.gyro_noise_std_rps, rel=0.3
    )


def test_imu_gyro_follows_a_constant_turn(world, jackal):
    client, _ = world
    robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.0)
    settle(robot)
    imu = ImuModel(ImuConfig(), rng=np.random.default_rng(1))
    gyro_z, truth = [], []

    def sample(now: float) -> None:
        if now > 1.0:
            reading = imu.measure(
                rotation=robot.rotation(),
                angular_velocity_world=robot.body_twist()[1],
                linear_acceleration_world=robot.linear_acceleration(),
            )
            gyro_z.append(reading.gyro[2])
            truth.append(robot.planar_velocity()[1])

    drive(robot, (0.0, 1.0), 3.0, on_step=sample)
    assert np.mean(gyro_z) - imu.gyro_bias[2] == pytest.approx(np.mean(truth), abs=0.005)
    assert np.mean(gyro_z) == pytest.approx(1.0, rel=0.1)


@pytest.mark.parametrize("dt", [0.01, 0.02])
@pytest.mark.parametrize("command", [(1.0, 0.0), (0.0, 1.0), (1.0, 0.5), (0.0, 0.3)])
def test_commands_track_at_coarser_physics_steps(jackal, dt, command):
    """The training profile steps physics at 0.02 s: the skid-steer must track as at 0.005 s,
    a slow turn in place (0.3 rad/s) included."""
    client = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(dt, physicsClientId=client)
        p.loadURDF("plane.urdf", physicsClientId=client)
        robot = Robot.spawn(client, jackal, name="r1", x=0.0, y=0.0, yaw=0.3)
        samples = []
        for k in range(int(round(5.3 / dt))):
            now = k * dt - 0.3  # 0.3 s to settle with no command
            if now >= 0:
                robot.set_command(*command, now)
            robot.step(dt, now)
            p.stepSimulation(physicsClientId=client)
            if now > 2.0:
                samples.append(robot.planar_velocity())
        v, w = np.mean(samples, axis=0)
        assert v == pytest.approx(command[0], abs=0.03)
        assert w == pytest.approx(command[1], abs=0.05)
    finally:
        p.disconnect(client)
