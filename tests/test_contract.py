"""Every registered extension keeps the same contract, and a new one is one class.

For every entry of every registry (allocators, plant engines, robust variants,
trajectory types): what applies of the verify identity, limits never exceeded
on a short run, bad keys rejected in one line, a second registration under its
name refused. Then a plant engine, a robust variant and a trajectory type
defined here, in this file, run through ``check``, ``run`` and ``sweep`` with no
other module touched.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app.runner import VERIFY_TOLERANCE, run, verify
from masterhelper.app.scenario import load
from masterhelper.cli import main
from masterhelper.control import REGISTRY as ALLOCATORS
from masterhelper.control import make_controller, register_allocator
from masterhelper.control.robust import (
    ROBUST_VARIANTS,
    RobustVariant,
    register_robust,
)
from masterhelper.errors import DuplicateName, InvalidValue, ScenarioError
from masterhelper.keys import Key
from masterhelper.motion.trajectories import TRAJECTORIES, Trajectory, register_trajectory
from masterhelper.sim import PLANTS, ClosedChain, PlantEngine, register_plant
from masterhelper.sim.plants import true_team

from conftest import ROOT

SHORT = {"simulation.duration": 0.04}
LIMIT_SLACK = 1e-9  # [N m]: the clip's round-off


def _within_limits(team, log) -> None:
    for i, arm in enumerate(team.arms):
        if arm.torque_limit is None:
            continue
        tau = np.abs(np.asarray(log.tau[i]) @ arm.limit_map.T)
        assert np.all(tau <= arm.torque_limit + LIMIT_SLACK), (arm.name, tau.max(axis=0))


def _one_line(exc: Exception, key: str) -> None:
    text = str(exc)
    assert "\n" not in text and key in text, text


# ------------------------------------------------------------ allocators
@pytest.mark.parametrize("name", list(ALLOCATORS))
def test_every_allocator_verifies_stays_within_limits_and_rejects_bad_options(name, tmp_path):
    # The identity holds where the team meets the demand: a box light enough for the master.
    light = load("ur5_pair_box", {**SHORT, "control.allocator": name, "payload.mass": 2.0})
    result = verify(light, states=4)
    assert result["saturated_states"] == 0
    assert max(result["max_joint_acc_error"], result["max_object_acc_error"]) \
        <= VERIFY_TOLERANCE, result
    # Limits hold where the master saturates (the bundled 12 kg box).
    sc = load("ur5_pair_box", {**SHORT, "control.allocator": name})
    out = run(sc, tmp_path / name, plots=False, replay=False)
    assert out.summary["allocator"] == name
    _within_limits(sc.team, out.log)
    with pytest.raises(ScenarioError) as err:
        load("ur5_pair_box", {f"control.options.{name}.no_such_option": 1})
    _one_line(err.value, f"control.options.{name}.no_such_option")


# ---------------------------------------------------------- plant engines
@pytest.mark.parametrize("engine", list(PLANTS))
def test_every_plant_engine_runs_within_limits_and_rejects_bad_keys(engine, tmp_path):
    sc = load("ur5_pair_box", {**SHORT, "plant.engine": engine, "simulation.dt": 1e-4})
    out = run(sc, tmp_path / engine, plots=False, replay=False)
    assert out.summary["plant"]["engine"] == engine and out.log.complete
    _within_limits(sc.team, out.log)
    if PLANTS[engine].KEYS:
        with pytest.raises(ScenarioError) as err:
            load("ur5_pair_box", {"plant.engine": engine, f"plant.{engine}.no_such_key": 1})
        _one_line(err.value, f"plant.{engine}.no_such_key")
        other = next((n for n in PLANTS if n != engine), None)
        if other is not None:  # an engine's table without the engine
            key = next(iter(PLANTS[engine].KEYS))
            default = PLANTS[engine].KEYS[key].default
            with pytest.raises(ScenarioError) as err:
                load("ur5_pair_box", {"plant.engine": other,
                                      f"plant.{engine}.{key}": default
                                      if default is not None else [1.0, 1.0]})
            _one_line(err.value, f"plant.{engine}")


# -------------------------------------------------------- robust variants
@pytest.mark.parametrize("variant", list(ROBUST_VARIANTS))
def test_every_robust_variant_runs_within_limits_and_rejects_bad_keys(variant, tmp_path):
    cls = ROBUST_VARIANTS[variant]
    allocator = (cls.ALLOCATORS or ("master-helper",))[0]
    sc = load("ur5_pair_box", {**SHORT, "control.robust": variant,
                               "control.allocator": allocator})
    out = run(sc, tmp_path / variant, plots=False, replay=False)
    assert out.summary["robust"]["variant"] == variant and out.log.complete
    assert set(out.summary["robust"]) == {"variant", *cls.KEYS}
    _within_limits(sc.team, out.log)
    if cls.KEYS:
        with pytest.raises(ScenarioError) as err:
            load("ur5_pair_box", {f"control.{variant}.no_such_key": 1})
        _one_line(err.value, f"control.{variant}.no_such_key")
    outside = [a for a in ALLOCATORS if not cls.applies_to(a)]
    if outside:  # a variant named with an allocator it does not apply to
        with pytest.raises(ScenarioError) as err:
            load("ur5_pair_box", {"control.robust": variant, "control.allocator": outside[0]})
        _one_line(err.value, "control.robust")


# ------------------------------------------------------- trajectory types
@pytest.mark.parametrize("kind", list(TRAJECTORIES))
def test_every_trajectory_type_rejects_another_types_keys_in_one_line(kind):
    mine = set(TRAJECTORIES[kind].schema())
    foreign = next(k for other in TRAJECTORIES.values() for k in other.KEYS if k not in mine)
    sc = load("paper_planar" if kind == "sinusoid" else "ur5_pair_box")
    assert sc.trajectory.type_name == kind
    with pytest.raises(ScenarioError) as err:
        load(sc.path, {f"trajectory.{foreign}": {"xyz": [0.0, 0.0, 0.0]}})
    _one_line(err.value, f"trajectory.{foreign}")
    assert "unknown key" in str(err.value) and kind in str(err.value)


def test_a_sinusoid_given_a_goal_names_the_key():
    with pytest.raises(ScenarioError, match=r"\[trajectory\.goal\]: unknown key for a sinusoid"):
        load("paper_planar", {"trajectory.goal": {"xyz": [0.0, 0.0, 0.0]}})


# --------------------------------------------------------------- names
@pytest.mark.parametrize("registry", [ALLOCATORS, PLANTS, ROBUST_VARIANTS, TRAJECTORIES],
                         ids=lambda r: r.kind)
def test_a_second_registration_under_a_name_is_refused(registry):
    first_name, first = next(iter(registry.items()))
    impostor = type("Impostor", (first,), {})
    with pytest.raises(DuplicateName, match=f"{registry.kind} {first_name!r} is already "
                                            "registered"):
        registry.register(impostor)
    assert registry[first_name] is first
    with pytest.raises(DuplicateName):
        register_allocator(type("Again", (ALLOCATORS["qp"],), {}))


def test_an_unknown_name_names_the_close_ones():
    with pytest.raises(InvalidValue, match="did you mean 'sliding'"):
        ROBUST_VARIANTS.lookup("slidin")


# ------------------------------------ extensions defined in this test file
class Hold(Trajectory):
    """The object held at one pose (a trajectory type defined in a test)."""

    type_name = "test-hold"
    summary = "hold a pose (defined in a test)"
    KEYS = {"pose": Key("placement", None, "the held placement", required=True)}

    def __init__(self, pose: pin.SE3, duration: float):
        self.pose, self.duration = pin.SE3(pose), float(duration)

    @classmethod
    def from_spec(cls, spec, duration):
        return cls(spec["pose"], duration)

    def sample(self, t):
        return pin.SE3(self.pose), np.zeros(6), np.zeros(6)


class DampedChain(PlantEngine):
    """The rigid chain with viscous joint friction of its own key (a test engine)."""

    name = "test-damped"
    summary = "rigid chain with its own damping key (defined in a test)"
    KEYS = {"viscous": Key("float", 0.5, "viscous friction [N m s/rad]", nonnegative=True)}

    @classmethod
    def check(cls, given):
        if given.get("viscous", 0.0) > 100.0:
            raise InvalidValue("plant.test-damped.viscous", given["viscous"], "expected <= 100")
        return {"viscous": given.get("viscous", cls.KEYS["viscous"].default)}

    @classmethod
    def build(cls, team, params, *, sim_dt, baumgarte):
        from masterhelper.sim.plant import JointFriction

        return ClosedChain(true_team(team, params), baumgarte=baumgarte,
                           friction=JointFriction(params.options["viscous"], 0.0, 0.01))

    @classmethod
    def report(cls, plant):
        return {"test-damped": {"viscous": _viscous(plant)}}

    @classmethod
    def files(cls, plant):
        return {"damping.txt": f"{_viscous(plant)}\n".encode()}


def _viscous(plant) -> float:
    return plant.friction.viscous if plant.friction is not None else 0.0  # None: no friction


class ScaledGains(RobustVariant):
    """The allocator with its PD gains scaled (a robust variant defined in a test)."""

    name = "test-scaled-gains"
    summary = "PD gains times a factor (defined in a test)"
    KEYS = {"factor": Key("float", 2.0, "gain factor", positive=True)}

    @classmethod
    def build(cls, team, allocator, kp, kd, *, control_dt, squeeze_N, options, settings):
        f = settings["factor"]
        return make_controller(team, allocator, [f * k for k in kp], [f * k for k in kd],
                               squeeze_N=squeeze_N, squeeze_hold=control_dt, **options)

    @classmethod
    def report(cls, controller, true_team, model_team):
        return {"test_gains": [float(k) for k in controller.kp]}


@pytest.fixture(scope="module")
def extensions():
    added = [(TRAJECTORIES, register_trajectory(Hold).type_name),
             (PLANTS, register_plant(DampedChain).name),
             (ROBUST_VARIANTS, register_robust(ScaledGains).name)]
    yield
    for registry, name in added:
        registry.pop(name)


@pytest.fixture
def scenario_here(extensions, tmp_path, monkeypatch):
    """``here.toml`` in the working folder: ur5_pair_box held at its start pose, on the
    test engine with the test variant."""
    text = (ROOT / "scenarios" / "ur5_pair_box.toml").read_text()
    text = re.sub(r"\[trajectory\].*?\n\n", '[trajectory]\ntype = "test-hold"\nduration = 0.04\n'
                  'pose = { xyz = [0.6, 0.0, 0.3] }\n\n', text, flags=re.S)
    text = text.replace('name = "ur5_pair_box"', 'name = "here"')
    text += ('\n[plant]\nengine = "test-damped"\n[plant.test-damped]\nviscous = 0.25\n')
    text = text.replace('allocator = "master-helper"',
                        'allocator = "master-helper"\nrobust = "test-scaled-gains"')
    (tmp_path / "here.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_extensions_from_a_test_file_run_through_check_run_and_sweep(scenario_here, capsys):
    # check: NAME finds NAME.toml in the working folder first.
    assert main(["check", "here"]) == 0
    assert "here.toml: ok" in capsys.readouterr().out
    # run: the engine's report and file, the variant's report, the held pose tracked.
    assert main(["run", "here", "--quiet", "--no-plots", "--no-replay", "--out", "r"]) == 0
    summary = json.loads((scenario_here / "r" / "summary.json").read_text())
    assert summary["plant"]["engine"] == "test-damped"
    assert summary["plant"]["test-damped"] == {"viscous": 0.25}
    assert summary["robust"] == {"variant": "test-scaled-gains", "factor": 2.0}
    assert summary["test_gains"] == [200.0, 200.0]
    assert (scenario_here / "r" / "damping.txt").read_text() == "0.25\n"
    assert summary["tracking"]["max_position_error_m"] < 1e-3
    # Their keys are checked like the built-ins', in one line.
    for key, value, expect in [("plant.test-damped.viscous", 1e3, "expected <= 100"),
                               ("plant.test-damped.visc", 1.0, "did you mean 'viscous'"),
                               ("control.test-scaled-gains.factor", 0.0, "> 0"),
                               ("trajectory.goal", {"xyz": [0, 0, 0]}, "unknown key")]:
        assert main(["check", "here", "--set", f"{key}={json.dumps(value)}"]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and key in err and expect in err, err
    # sweep: on an in-process Dask cluster (its workers share this process's registries).
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        code = main(["sweep", "here", "--grid", "plant.test-damped.viscous=0.0,1.0",
                     "--scheduler", cluster.scheduler_address, "--out", "sw", "--quiet"])
    assert code == 0, capsys.readouterr().err
    from masterhelper.app.sweep import read_results

    rows = read_results(scenario_here / "sw" / "results.csv")
    assert [r["plant.test-damped.viscous"] for r in rows] == ["0.0", "1.0"]
    assert all(r["complete"] == "true" for r in rows)
    assert {r["robust.factor"] for r in rows} == {"2.0"}  # each point ran the test variant
