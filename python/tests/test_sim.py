"""The sim bindings: plant, references, data sets, errors."""

from __future__ import annotations

import numpy as np
import pytest

import koopman_mpc as km
from koopman_mpc import sim

from conftest import bicycle_rk4


def test_plant_step_matches_an_independent_rk4():
    plant = sim.Plant(0.05)
    params = sim.plant_params()
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.uniform([-5, -5, -3], [5, 5, 3])
        u = rng.uniform([-1.5, -0.6], [1.5, 0.6])
        np.testing.assert_allclose(plant.step(x, u), bicycle_rk4(params, x, u, 0.05), rtol=0, atol=1e-12)


def test_rollout_is_repeated_steps_and_saturates():
    plant = sim.Plant(0.02)
    u = np.array([[1.0, 0.2], [3.0, 1.0], [-0.5, -0.1]])
    traj = plant.rollout([0.0, 0.0, 0.3], u)
    assert traj.shape == (4, 3)
    x = np.array([0.0, 0.0, 0.3])
    for k in range(3):
        x = plant.step(x, u[k], 0.02 * k)
        np.testing.assert_array_equal(traj[k + 1], x)
    np.testing.assert_array_equal(plant.applied_input([3.0, 1.0]), [1.5, 0.6])


def test_plant_config_and_disturbance():
    plant = sim.Plant(0.05, {"params": {"wheelbase": 0.6}, "substeps": 2}, disturbance={"scenario": "constant", "state_amplitude": [0.1, 0.0, 0.0]})
    assert plant.config["params"]["wheelbase"] == 0.6
    assert plant.config["substeps"] == 2
    x = plant.step([0, 0, 0], [0.0, 0.0])
    np.testing.assert_allclose(x, [0.005, 0, 0], atol=1e-15)
    toml = sim.Plant(0.05, 'substeps = 3\n[params]\nwheelbase = 0.7\n')
    assert toml.config["params"]["wheelbase"] == 0.7


def test_reference_shapes_and_circle_geometry():
    r = sim.reference("circle", 0.05, 10.0)
    assert r["x_r"].shape == (201, 3) and r["u_r"].shape == (201, 2) and r["t"].shape == (201,)
    np.testing.assert_allclose(np.diff(r["t"]), 0.05)
    # heading is continuous (unwrapped)
    assert np.max(np.abs(np.diff(r["x_r"][:, 2]))) < 0.5
    # a circle: constant curvature and distance from the centre
    k = r["curvature"]
    assert np.ptp(k) < 1e-9 and k[0] > 0
    for name in ("double-lane-change", "square", "figure-eight"):
        assert sim.reference(name, 0.05, 5.0)["x_r"].shape == (101, 3)
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.5], [3.0, 3.0, 1.5]])
    assert sim.reference(pts, 0.1, 3.0)["x_r"].shape == (31, 3)
    d = sim.reference({"kind": "circle", "radius": 3.0}, 0.05, 1.0)
    assert d["curvature"][0] == pytest.approx(1 / 3.0, rel=1e-9)


def test_dataset_generation_is_seeded_and_split_80_10_10(small_splits):
    a = sim.generate_dataset({"trajectories": 20, "steps": 10, "seed": 9})
    b = sim.generate_dataset({"trajectories": 20, "steps": 10, "seed": 9})
    c = sim.generate_dataset({"trajectories": 20, "steps": 10, "seed": 10})
    np.testing.assert_array_equal(a["x"], b["x"])
    assert not np.array_equal(a["x"], c["x"])
    assert a["x"].shape == (20, 11, 3) and a["u"].shape == (20, 10, 2)
    np.testing.assert_array_equal(a["x"][:, 0], 0.0)
    # the recorded trajectory is the plant driven by the recorded inputs
    plant = sim.Plant(a["dt"])
    np.testing.assert_allclose(plant.rollout(a["x"][3, 0], a["u"][3]), a["x"][3], atol=1e-12)
    sizes = {k: v["x"].shape[0] for k, v in small_splits.items()}
    assert sizes == {"train": 240, "val": 30, "test": 30}
    for key in ("dt", "wheelbase", "rear_axle_distance", "understeer_gain", "substeps", "v_max", "delta_max", "seed"):
        assert key in small_splits["train"]
    far = sim.generate_far_test({"trajectories": 10, "steps": 5}, {"trajectories": 7, "radius": 20.0})
    assert far["x"].shape == (7, 6, 3)
    assert np.all(np.abs(far["x"][:, 0, :2]) <= 20.0) and np.any(far["x"][:, 0, :2] != 0)


def test_dataset_file_round_trip(tmp_path, small_splits):
    path = tmp_path / "train.npz"
    sim.save_dataset(path, small_splits["train"])
    back = sim.load_dataset(path)
    np.testing.assert_array_equal(back["x"], small_splits["train"]["x"])
    assert back["dt"] == small_splits["train"]["dt"]
    # a split dict read back from disk splits again
    again = sim.split_dataset(back, {"trajectories": 240, "steps": 60})
    assert sum(v["x"].shape[0] for v in again.values()) == 240


def test_wrap_angle():
    assert sim.wrap_angle(np.pi) == pytest.approx(np.pi)
    assert sim.wrap_angle(3 * np.pi + 0.1) == pytest.approx(-np.pi + 0.1)
    np.testing.assert_allclose(sim.wrap_angle(np.array([4.0, -4.0, 0.5])), [4 - 2 * np.pi, 2 * np.pi - 4, 0.5])


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda p: p.step([0.0, 0.0], [1.0, 0.0]), ["`x`", "(3,)", "(2,)"]),
        (lambda p: p.step(np.zeros(3, dtype=np.float32), [1.0, 0.0]), ["`x`", "float32"]),
        (lambda p: p.step(np.zeros(3), [1.0, np.nan]), ["`u`", "non-finite"]),
        (lambda p: p.rollout(np.zeros(3), np.zeros((4, 3))), ["`u`", "(S, 2)", "(4, 3)"]),
        (lambda p: p.step("abc", [1.0, 0.0]), ["`x`"]),
    ],
)
def test_bad_arrays_raise_value_error_naming_the_argument(call, words):
    plant = sim.Plant(0.05)
    with pytest.raises(ValueError) as e:
        call(plant)
    for w in words:
        assert w in str(e.value)


def test_python_sequences_are_accepted():
    plant = sim.Plant(0.05)
    np.testing.assert_array_equal(plant.step([0, 0, 0], [1, 0]), plant.step(np.zeros(3), np.array([1.0, 0.0])))


def test_rust_errors_arrive_with_their_message():
    with pytest.raises(km.SimError, match=r"invalid `dt` = 0: allowed \(0, 10\]"):
        sim.Plant(0.0)
    with pytest.raises(km.SimError, match="plant.substeps"):
        sim.Plant(0.05, {"substeps": 0})
    with pytest.raises(km.KmpcError, match="unknown field `wheelbas`"):
        sim.Plant(0.05, {"params": {"wheelbas": 1.0}})
    with pytest.raises(km.SimError, match="dataset.trajectories"):
        sim.generate_dataset({"trajectories": 0})
    with pytest.raises(km.SimError, match="invalid `reference` = `spiral`"):
        sim.reference("spiral", 0.05, 1.0)
    with pytest.raises(OSError, match="no-such-file.csv"):
        sim.reference("csv:/no-such-file.csv", 0.05, 1.0)
    with pytest.raises(km.KmpcError, match="TOML"):
        sim.Plant(0.05, "substeps = = 3")
    # all of them are ValueErrors
    assert issubclass(km.SimError, ValueError) and issubclass(km.ModelError, km.KmpcError)


def test_bad_dataset_dict_is_refused():
    d = sim.generate_dataset({"trajectories": 4, "steps": 5})
    bad = dict(d, u=d["u"][:, :4])
    with pytest.raises(ValueError, match=r"data\[\"u\"\]"):
        sim.split_dataset(bad)
    nan = dict(d, x=d["x"].copy())
    nan["x"][1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        sim.split_dataset(nan)
    with pytest.raises(ValueError, match="missing key `dt`"):
        sim.split_dataset({"x": d["x"], "u": d["u"]})


def test_the_default_robot_is_the_plant_stepped_in_place():
    plant = sim.Plant(0.05)
    robot = sim.Robot(0.05, x0=[0.1, -0.2, 3.0])
    x = np.array([0.1, -0.2, 3.0])
    for k in range(50):
        u = [2.0 * np.sin(0.1 * k), 0.9 * np.cos(0.07 * k)]
        np.testing.assert_array_equal(robot.measured, x)
        robot.step(u)
        x = plant.step(x, u, 0.05 * k)
        np.testing.assert_array_equal(robot.state, x)
        np.testing.assert_array_equal(robot.actuators, plant.applied_input(u))
    assert robot.k == 50 and robot.in_flight.shape == (0, 2)


def test_the_realistic_robot_by_hand():
    robot = sim.Robot(0.05, {"robot": "realistic", "seed": 2})
    assert robot.parts["delay"] == 1
    assert robot.parts["measurement"]["heading"] == "wrapped"
    u = [1.0, 0.2]
    robot.step(u)
    # the command is in flight: the robot stands still, the actuators at rest
    np.testing.assert_array_equal(robot.state, 0.0)
    np.testing.assert_array_equal(robot.actuators, 0.0)
    np.testing.assert_array_equal(robot.in_flight, [u])
    robot.step(u)
    # it arrives: v rate-limited to 2 m/s² · 0.05 s, δ through the lag α = 1 − exp(−Ts/τ_δ)
    alpha = 1.0 - np.exp(-0.05 / 0.1)
    np.testing.assert_allclose(robot.actuators, [0.1, 0.2 * alpha], rtol=0, atol=1e-15)
    assert robot.state[0] > 0.0
    # noisy and seeded; another seed, another noise
    again = sim.Robot(0.05, {"robot": "realistic", "seed": 2})
    other = sim.Robot(0.05, {"robot": "realistic", "seed": 3})
    for r in (again, other):
        r.step(u)
        r.step(u)
    np.testing.assert_array_equal(again.measured, robot.measured)
    assert not np.array_equal(other.measured, robot.measured)
    assert 0 < np.linalg.norm(robot.measured - robot.state) < 0.1


def test_a_wrapped_heading_and_bad_robot_tables():
    robot = sim.Robot(0.05, {"measurement": {"heading": "wrapped"}}, x0=[0.0, 0.0, 3.0 * np.pi + 0.25])
    assert robot.measured[2] == pytest.approx(-np.pi + 0.25)
    assert robot.state[2] == 3.0 * np.pi + 0.25
    with pytest.raises(km.SimError, match="plant.delay"):
        sim.Robot(0.05, {"delay": 9})
    with pytest.raises(km.SimError, match=r"plant.measurement.position_std"):
        sim.Robot(0.05, {"measurement": {"position_std": -1.0}})
    with pytest.raises(km.KmpcError, match="unknown field `positon_std`"):
        sim.Robot(0.05, {"measurement": {"positon_std": 0.01}})


def test_a_realistic_data_set_holds_measured_poses_and_the_commands_sent():
    ideal = sim.generate_dataset({"trajectories": 6, "steps": 30, "seed": 1})
    real = sim.generate_dataset({"trajectories": 6, "steps": 30, "seed": 1, "plant": {"robot": "realistic"}})
    np.testing.assert_array_equal(real["u"], ideal["u"])
    assert not np.array_equal(real["x"], ideal["x"])
    assert np.all(np.abs(real["x"][:, 0, :2]) < 0.1) and np.any(real["x"][:, 0] != 0.0)
