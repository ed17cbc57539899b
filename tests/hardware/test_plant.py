"""The simulated plant: physics sanity, actuation layers, workspace, non-PCC shape, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from hardware.plant import PlantConfig, PlantInputError, SimulatedPlant, load_plant_config


def config_with(**sections: dict) -> PlantConfig:
    """The default config with some fields replaced, e.g. gravity={"tilt_deg": 0.0}."""
    data = PlantConfig().model_dump(mode="json")
    for section, fields in sections.items():
        data[section].update(fields)
    return PlantConfig.model_validate(data)


NO_SPREAD = {k: 0.0 for k in PlantConfig().fabrication.model_dump()}
TOTAL_MM = 5.0 + 30.0 + 10.0 + 30.0 + 8.0


def settle(plant: SimulatedPlant, targets_kpa, dt_s: float = 30.0):
    plant.set_pressure_targets_kpa(targets_kpa)
    plant.step(dt_s)
    return plant.tip_pose()


def test_zero_pressure_is_straight_up_to_gravity_sag() -> None:
    flat = SimulatedPlant(config_with(fabrication=NO_SPREAD, gravity={"tilt_deg": 0.0}), 0)
    np.testing.assert_allclose(flat.tip_pose().as_array(), [TOTAL_MM, 0.0, 0.0], atol=1e-9)
    backbone = flat.backbone_mm()
    np.testing.assert_allclose(backbone[:, 1], 0.0, atol=1e-12)
    assert backbone[0].tolist() == [0.0, 0.0]

    tilted = SimulatedPlant(config_with(fabrication=NO_SPREAD), 0).tip_pose()
    assert abs(tilted.x_mm - TOTAL_MM) < 0.1
    assert -4.0 < tilted.y_mm < -0.5  # a few mm of sag, downhill (-y)
    assert -4.0 < tilted.theta_deg < 0.0


def test_backbone_ends_in_a_straight_tip_and_follows_the_stage() -> None:
    plant = SimulatedPlant(config_with(fabrication=NO_SPREAD), 0)
    settle(plant, [40.0, 20.0])
    backbone = plant.backbone_mm()
    assert np.linalg.norm(backbone[-1] - backbone[-2]) == pytest.approx(8.0)
    plant.set_stage_carriage_mm(20.0)
    np.testing.assert_allclose(plant.backbone_mm(), backbone + [20.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(("chamber", "sign"), [(0, 1.0), (1, -1.0)])
def test_bending_rises_monotonically_with_pressure(chamber: int, sign: float) -> None:
    plant = SimulatedPlant(load_plant_config(None), 3)
    lateral = []
    for p in np.arange(0.0, 61.0, 6.0):
        targets = [0.0, 0.0]
        targets[chamber] = p
        lateral.append(sign * settle(plant, targets, 10.0).y_mm)
    rises = np.diff(lateral)
    assert np.all(rises[1:] > 0.3)  # above the dead band, every step bends further
    assert lateral[-1] - lateral[0] > 20.0


@pytest.mark.parametrize("width", [0.05, 0.1])
def test_hysteresis_loop_width_matches_config(width: float) -> None:
    config = config_with(fabrication=NO_SPREAD, hysteresis={"loop_width_fraction": width},
                         creep={"amplitudes": [], "time_constants_s": []},
                         sensor={"noise_sigma_kpa": 0.0})
    plant = SimulatedPlant(config, 0)
    up = np.arange(0.0, 60.5, 1.0)
    rising = [settle(plant, [p, 0.0], 3.0).y_mm for p in up]
    falling = [settle(plant, [p, 0.0], 3.0).y_mm for p in up[::-1]][::-1]
    mid = rising[30]  # bend reached at 30 kPa on the rising branch
    p_falling = np.interp(mid, falling, up)
    measured = (30.0 - p_falling) / 60.0
    assert measured == pytest.approx(width, abs=0.004)


def test_pump_reaches_target_in_about_1_5_s_and_vent_empties() -> None:
    plant = SimulatedPlant(load_plant_config(None), 0)
    for target in (10.0, 35.0, 60.0):
        start = plant.true_pressures_kpa()[0]
        plant.set_pressure_targets_kpa([target, target / 2])
        plant.step(0.5)
        assert abs(plant.true_pressures_kpa()[0] - target) > 0.3 * abs(target - start)
        plant.step(1.0)
        np.testing.assert_allclose(plant.true_pressures_kpa(), [target, target / 2], atol=0.5)
        plant.step(5.0)
        np.testing.assert_allclose(plant.sensor_pressures_kpa(), [target, target / 2], atol=1.0)
    plant.vent()
    plant.step(1.0)
    assert np.all(plant.true_pressures_kpa() < 0.01)
    assert plant.pressure_targets_kpa().tolist() == [0.0, 0.0]
    assert plant.time_s == pytest.approx(3 * 6.5 + 1.0)


def test_creep_keeps_bending_after_the_pressure_settled() -> None:
    plant = SimulatedPlant(config_with(sensor={"noise_sigma_kpa": 0.0}), 0)
    early = settle(plant, [50.0, 0.0], 2.0).y_mm
    late = settle(plant, [50.0, 0.0], 60.0).y_mm
    assert 0.3 < late - early < 3.0


def test_layers_twist_elongation_and_coupling() -> None:
    base = SimulatedPlant(config_with(fabrication=NO_SPREAD), 0)
    untwisted = SimulatedPlant(config_with(fabrication=NO_SPREAD,
                                           actuation={"max_twist_deg": 0.0}), 0)
    for plant in (base, untwisted):
        settle(plant, [60.0, 0.0])
    assert base.bend_angles_deg()[0] < untwisted.bend_angles_deg()[0] - 1.0
    backbone = base.backbone_mm()
    arc_mm = np.linalg.norm(np.diff(backbone, axis=0), axis=1).sum()
    assert arc_mm == pytest.approx(TOTAL_MM + 0.05 * 30.0, abs=0.05)
    settle(base, [0.0, 60.0])
    assert base.bend_angles_deg()[0] < -3.0  # the distal lumen bends the proximal segment


def workspace(plant: SimulatedPlant, n: int = 7) -> np.ndarray:
    grid = np.linspace(0.0, 60.0, n)
    return np.array([settle(plant, [p1, p2], 20.0).as_array()
                     for p1 in grid for p2 in grid])


@pytest.mark.parametrize("seed", [0, 1])
def test_workspace_is_narrow_in_x_wide_in_y(seed: int) -> None:
    poses = workspace(SimulatedPlant(load_plant_config(None), seed))
    rx, ry = np.ptp(poses[:, 0]), np.ptp(poses[:, 1])
    assert 55.0 <= np.hypot(rx, ry) <= 70.0
    assert rx < ry / 3.0
    assert np.all(np.abs(poses[:, 2]) < 90.0)


def pcc_backbone(params, fractions, geometry) -> np.ndarray:
    """Backbone points of a PCC catheter at the given per-section length fractions."""
    bend1, bend2 = params
    lengths = (geometry.base_length_mm, geometry.segment_lengths_mm[0],
               geometry.link_length_mm, geometry.segment_lengths_mm[1], geometry.tip_length_mm)
    bends = (0.0, bend1, 0.0, bend2, 0.0)
    origin, heading, points = np.zeros(2), 0.0, []
    for length, bend, u in zip(lengths, bends, fractions, strict=True):
        s = np.append(u, 1.0) * length
        if abs(bend) < 1e-9:
            local = np.stack([s, 0.0 * s], axis=1)
        else:
            k = bend / length
            local = np.stack([np.sin(k * s) / k, (1.0 - np.cos(k * s)) / k], axis=1)
        rot = np.array([[np.cos(heading), -np.sin(heading)], [np.sin(heading), np.cos(heading)]])
        world = origin + local @ rot.T
        points.append(world[:-1])
        origin, heading = world[-1], heading + bend
    return np.concatenate(points)


def test_plant_is_not_pcc() -> None:
    config = config_with(fabrication=NO_SPREAD)
    plant = SimulatedPlant(config, 0)
    layout = plant._layout
    counts = [2, layout.segment_counts[0], 4, layout.segment_counts[1], 1]
    fractions = [np.arange(1, n + 1) / n for n in counts]
    fractions[0] = np.concatenate([[0.0], fractions[0]])
    tip_errors = {}
    for targets in [(0.0, 0.0), (60.0, 0.0), (30.0, 30.0), (60.0, 60.0)]:
        settle(plant, targets)
        backbone = plant.backbone_mm()
        guess = np.radians(plant.bend_angles_deg())
        fit = least_squares(
            lambda q, b=backbone: (pcc_backbone(q, fractions, config.geometry) - b).ravel(),
            guess)
        error = np.linalg.norm(fit.fun.reshape(-1, 2), axis=1)
        tip_errors[targets] = error[-1]
    assert tip_errors[(0.0, 0.0)] < 0.2  # gravity sag alone is close to constant curvature
    assert max(tip_errors.values()) > 2.5  # tapered, elongated, stiffened segments are not


def _random_walk(plant: SimulatedPlant, seed: int, n: int) -> tuple[np.ndarray, ...]:
    """The collection protocol at 2 Hz: commanded, measured pressures and the true tip."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    q, rows = np.zeros(2), []
    for _ in range(n):
        q = np.clip(q + rng.choice((-1.0, 1.0), 2) * rng.integers(0, 11, 2), 0.0, 60.0)
        plant.set_pressure_targets_kpa(q)
        plant.step(0.5)
        rows.append((q.copy(), plant.sensor_pressures_kpa(), plant.backbone_mm()[-1]))
    return tuple(np.array(col) for col in zip(*rows, strict=True))


def test_pcc_baseline_fitted_to_the_data_is_several_mm_off() -> None:
    """The paper's PCC baseline (bend angles quadratic in pressure) on held-out random walks.

    With the commanded pressures it misses pump lag, hysteresis and creep; even with the
    measured ones, the shape itself (taper, elongation, twist, gravity) is not PCC.
    """
    config = load_plant_config(None)
    geometry = config.geometry
    ends = [np.array([1.0])] * 5

    def tips(params: np.ndarray, q: np.ndarray) -> np.ndarray:
        bends = np.stack([params[0] + params[1] * q[:, 0] + params[2] * q[:, 0] ** 2,
                          params[3] + params[4] * q[:, 1] + params[5] * q[:, 1] ** 2], axis=1)
        return np.array([pcc_backbone(b, ends, geometry)[-1] for b in bends])

    train = _random_walk(SimulatedPlant(config, 0), seed=1, n=300)
    test = _random_walk(SimulatedPlant(config, 0), seed=2, n=200)
    errors = {}
    for which, column in (("commanded", 0), ("measured", 1)):
        fit = least_squares(lambda p, c=column: (tips(p, train[c]) - train[2]).ravel(),
                            np.array([0.0, 0.01, 0.0, 0.0, -0.01, 0.0]))
        miss = np.linalg.norm(tips(fit.x, test[column]) - test[2], axis=1)
        errors[which] = (float(np.sqrt(np.mean(miss**2))), float(miss.max()))
    assert errors["commanded"][0] > 4.0, errors
    assert errors["measured"][0] > 1.5 and errors["measured"][1] > 4.0, errors


def test_same_seed_is_bit_identical_and_different_seed_differs() -> None:
    config = load_plant_config(None)
    seed = np.random.SeedSequence(42)

    def run(s) -> tuple[np.ndarray, np.ndarray]:
        plant = SimulatedPlant(config, s)
        rng = np.random.default_rng(7)
        sensed, shapes = [], []
        for _ in range(20):
            plant.set_pressure_targets_kpa(rng.uniform(0.0, 60.0, 2))
            plant.step(0.5)
            sensed.append(plant.sensor_pressures_kpa())
            shapes.append(plant.backbone_mm())
        return np.array(sensed), np.array(shapes)

    first, again, other = run(seed), run(seed), run(np.random.SeedSequence(43))
    quiet = SimulatedPlant(config, seed)  # same commands, but no shape asked for on the way
    rng = np.random.default_rng(7)
    for _ in range(20):
        quiet.set_pressure_targets_kpa(rng.uniform(0.0, 60.0, 2))
        quiet.step(0.5)
    assert np.array_equal(quiet.backbone_mm(), first[1][-1])
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert not np.allclose(first[1], other[1])
    assert np.array_equal(run(42)[1], first[1])


def test_trajectory_does_not_depend_on_how_time_is_split() -> None:
    coarse, fine = (SimulatedPlant(load_plant_config(None), 5) for _ in range(2))
    for targets in ([20.0, 50.0], [60.0, 0.0], [5.0, 30.0]):
        for plant in (coarse, fine):
            plant.set_pressure_targets_kpa(targets)
        coarse.step(2.5)
        for _ in range(250):
            fine.step(0.01)
        assert np.array_equal(coarse.true_pressures_kpa(), fine.true_pressures_kpa())
    assert np.array_equal(coarse.backbone_mm(), fine.backbone_mm())


@pytest.mark.parametrize("targets", [[1.0], [np.nan, 1.0], [-1.0, 0.0], [0.0, 101.0]])
def test_bad_commands_are_refused(targets) -> None:
    plant = SimulatedPlant(load_plant_config(None), 0)
    with pytest.raises(PlantInputError):
        plant.set_pressure_targets_kpa(targets)
    with pytest.raises(PlantInputError, match="time step"):
        plant.step(-1.0)


def test_documented_example_simulates_a_different_catheter() -> None:
    root = Path(__file__).resolve().parents[2]
    example = SimulatedPlant(load_plant_config(root / "docs" / "examples" / "plant-config.json"), 0)
    default = SimulatedPlant(load_plant_config(None), 0)
    straight = example.tip_pose()
    assert straight.x_mm == pytest.approx(8.0 + 32.0 + 12.0 + 28.0 + 8.0, abs=0.3)
    bent = [settle(plant, [60.0, 30.0]).as_array() for plant in (example, default)]
    assert np.linalg.norm(bent[0][:2] - bent[1][:2]) > 1.0
