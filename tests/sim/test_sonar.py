"""HC-SR04 model: beam geometry, noise, dropout and outlier statistics, timing."""

from __future__ import annotations

import numpy as np
import pytest
from wheelarm_sim.sonar import Echo, measure, true_echo
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.geometry import make_pose, rot_x

from .conftest import Rig, make_config
from .test_contact import finger_velocity


def sonar_facing_wall(world: SimWorld, u: float, v: float, height_m: float, tilt_deg: float):
    """A sonar pose at wall (u, v, height), its beam tilted ``tilt_deg`` from the normal."""
    axes = np.diag([1.0, -1.0, -1.0]) @ rot_x(np.deg2rad(tilt_deg))  # z = -n, tilted about u
    return world.scene.wall_pose @ make_pose(axes, (u, v, height_m))


def test_range_is_perpendicular_inside_the_cone_and_along_its_edge_outside() -> None:
    world = SimWorld(make_config("sim.sonar_cone_deg=15"), LockstepClock())
    off_plate_u = world.scene.plate_size_m[0]  # a plate width to the side: bare wall
    half = 7.5
    for tilt in (0.0, 5.0, 7.0):
        echo = true_echo(world.scene, sonar_facing_wall(world, off_plate_u, 0, 0.5, tilt), 15, 35)
        assert echo.range_m == pytest.approx(0.5, abs=1e-9)
    for tilt in (12.0, 25.0, 40.0):
        echo = true_echo(world.scene, sonar_facing_wall(world, off_plate_u, 0, 0.5, tilt), 15, 35)
        expected = 0.5 / np.cos(np.deg2rad(tilt - half))
        assert echo.range_m == pytest.approx(expected, abs=1e-9)
    # Too oblique: the ping reflects away and never returns.
    echo = true_echo(world.scene, sonar_facing_wall(world, off_plate_u, 0, 0.5, 45.0), 15, 35)
    assert echo.range_m is None


def test_plate_and_caps_stand_proud_of_the_wall() -> None:
    world = SimWorld(make_config(), LockstepClock())
    scene = world.scene
    free = true_echo(scene, sonar_facing_wall(world, scene.plate_size_m[0], 0, 0.3, 0), 15, 35)
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    plate_spot = (hw - 0.004, -hh + 0.004)  # a plate corner, away from every button
    assert scene.button_at(*plate_spot) is None
    plate = true_echo(scene, sonar_facing_wall(world, *plate_spot, 0.3, 0), 15, 35)
    cap = true_echo(scene, sonar_facing_wall(world, *scene.buttons[0].center_uv_m, 0.3, 0), 15, 35)
    assert free.range_m is not None and plate.range_m is not None and cap.range_m is not None
    assert free.range_m - plate.range_m == pytest.approx(scene.plate_thickness_m)
    assert plate.range_m - cap.range_m == pytest.approx(scene.cap_height_m)


def test_range_limits_of_the_hc_sr04() -> None:
    rng = np.random.default_rng(0)
    assert measure(Echo(0.01, 0.0), rng, 0.0, 0.0, 0.0) == (None, "out_of_range")
    assert measure(Echo(4.5, 0.0), rng, 0.0, 0.0, 0.0) == (None, "no_echo")
    assert measure(Echo(None, 0.0), rng, 0.0, 0.0, 0.0) == (None, "no_echo")
    assert measure(Echo(1.234, 0.0), rng, 0.0, 0.0, 0.0) == (1.234, "ok")


def test_noise_dropout_and_outlier_rates_match_the_config() -> None:
    noise, dropout, outlier = 0.004, 0.08, 0.04
    world = SimWorld(
        make_config(
            f"sim.sonar_noise_m={noise}",
            f"sim.faults.sonar_dropout_rate={dropout}",
            f"sim.faults.sonar_outlier_rate={outlier}",
        ),
        LockstepClock(),
    )
    truth = world.sonar_true_range()
    assert truth is not None
    n = 12000
    readings = [world.sonar_reading(k) for k in range(n)]
    distances = np.array([d for d, status in readings if status == "ok"])
    dropped = sum(status == "no_echo" for _, status in readings) / n
    assert dropped == pytest.approx(dropout, abs=4 * np.sqrt(dropout * (1 - dropout) / n))
    err = distances - truth
    wild = np.abs(err) > 6 * noise
    # A uniform outlier on 2–400 cm lands within ±6σ of the truth 1.2 % of the time.
    expected_wild = outlier * (1 - 12 * noise / 3.98)
    sigma = np.sqrt(expected_wild * (1 - expected_wild) / len(distances))
    assert wild.mean() == pytest.approx(expected_wild, abs=4 * sigma)
    inliers = err[~wild]
    assert inliers.std() == pytest.approx(noise, rel=0.04)
    assert abs(inliers.mean()) < 4 * noise / np.sqrt(len(inliers))


async def test_driver_readings_scatter_around_the_true_echo(rig_factory) -> None:
    rig: Rig = await rig_factory(
        "sim.faults.sonar_dropout_rate=0", "sim.faults.sonar_outlier_rate=0"
    )
    truth = rig.world.sonar_true_range()
    assert truth is not None and 0.28 < truth < 0.5
    readings = [await rig.run(rig.sonar.read(), step_s=0.02) for _ in range(40)]
    assert all(r.status == "ok" for r in readings)
    values = np.array([r.distance_m for r in readings])
    assert np.mean(values) == pytest.approx(truth, abs=4 * 0.003 / np.sqrt(40))
    assert 0.0015 < np.std(values) < 0.0045


async def test_readings_come_at_the_configured_rate_and_wait_for_the_next_ping(
    rig_factory,
) -> None:
    rig: Rig = await rig_factory("sim.sonar_hz=16")
    stamps = []
    for _ in range(12):
        reading = await rig.run(rig.sonar.read())
        # Delivered at its ping time (within the test's 5 ms time step), not before.
        assert reading.stamp_s <= rig.clock.now() < reading.stamp_s + 0.0051
        stamps.append(reading.stamp_s)
    assert np.allclose(np.diff(stamps), 1 / 16)


async def test_a_ping_read_late_measures_the_arm_where_it_was_at_the_ping(rig_factory) -> None:
    """A busy host asks for a ping late; the sensor measured at the ping's time all the same,
    as the HC-SR04 does, so the reading's stamp and its distance belong together."""
    rig: Rig = await rig_factory(
        "sim.sonar_noise_m=0", "sim.faults.sonar_dropout_rate=0", "sim.faults.sonar_outlier_rate=0"
    )
    world = rig.world
    away = finger_velocity(world, 0.05 * np.asarray(world.scene.normal_base))

    async def move_until(until_s: float) -> None:
        while rig.clock.now() < until_s - 1e-12:
            await rig.arm.command_velocity(away)
            await rig.clock.advance(min(0.01, until_s - rig.clock.now()))

    k = world.sonar_sample_index_at(rig.clock.now()) + 2
    await move_until(world.sonar_sample_time(k))
    at_ping = world.sonar_true_range()
    await move_until(rig.clock.now() + 0.2)
    now = world.sonar_true_range()
    assert at_ping is not None and now is not None and now - at_ping > 0.005
    distance, status = world.sonar_reading(k)
    assert status == "ok"
    assert distance == pytest.approx(at_ping, abs=1e-9)
