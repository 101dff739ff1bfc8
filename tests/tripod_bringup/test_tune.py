"""tripod-tune (issue 27): the plan, the parametrisation, the objective, and tiny studies on
a real Dask cluster (in-process workers: the cells are the sweep's, run as they run there).

- the shipped plan holds every kind of held-out cell the issue asks for, and a plan whose
  held-out cell is also a training cell is refused;
- the parametrisation contains the hand-tuned gains (trial 0 is the shipped config);
- the objective is the declared one (footing penalty, chattering budget);
- a tiny study (3 trials of DHSMC on 2 one-second cells) is reproducible from its seed:
  the same trials, parameters and values, the same best;
- interrupted mid-trial and resumed, it is the same study;
- tuning never runs a held-out cell: every cell the studies ran is a training cell.

The tiny studies cost about 10 cells of ~0.6 s of CPU each. Wall-clock limits guard
against a hang only; every expectation is a number or a key.
"""
from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import pytest

import tripod_bringup.sweep.tune as tune
from tripod_bringup.sweep.grid import run_cell
from tripod_bringup.sweep.tune_plan import load_plan, parse_plan, scenario_key
from tripod_bringup.sweep.tune_space import spaces
from tripod_controller.laws import DISTURBANCE_BOUND, DhsmcConfig, IdConfig, IsmcConfig

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
SHORT_SCENARIO = {"start_hold_s": 0.05, "to_corner_s": 0.15, "side_s": 0.15, "back_s": 0.15,
                  "end_hold_s": 0.05, "square_side_m": 0.02, "arm_start_s": 0.05,
                  "arm_duration_s": 0.5, "arm_target_rad": 0.5, "shock_start_s": 0.2,
                  "shock_end_s": 0.3, "load_start_s": 0.4}
TINY = {"trials": 3, "seed": 7, "startup_trials": 1, "scenario": SHORT_SCENARIO,
        "training": [{"name": "paper", "seed": 1000},
                     {"name": "hip pitch", "disturbance_joint": "leg2_hip_pitch",
                      "seed": 1001}],
        "held_out": [{"name": "other seed", "seed": 0},
                     {"name": "knee", "disturbance_joint": "leg2_knee", "seed": 0}],
        "statistics": {"seeds": [0, 1]}}
HANG_S = 300


def _space(law, eps=DISTURBANCE_BOUND, period=0.002):
    return spaces(control_period_s=period, eps=eps, torque_nm=3.0,
                  leg_torque_limits_nm=[6, 15, 10] * 3)[law]


def _same_config(a, b):
    for name in a.__dataclass_fields__:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)),
                                      err_msg=name)


# ---- the plan -----------------------------------------------------------------------------

@pytest.mark.core
def test_the_shipped_plan_holds_every_kind_of_held_out_cell_and_none_of_training():
    plan = load_plan(CONFIG / "tune.yaml")
    assert all(plan.coverage().values()), plan.coverage()
    assert {c.disturbance_joint for c in plan.training} >= {"leg1_hip_yaw", "leg2_hip_pitch",
                                                           "leg3_knee"}
    train = {scenario_key(c) for c in plan.training}
    assert not train & {scenario_key(c) for c in plan.evaluation}
    # every held-out cell differs from training in a value training never had, or its seed
    assert all(plan.novelty(c) for c in plan.held_out)
    assert not {c.seed for c in plan.training} & {c.seed for c in plan.evaluation}
    assert {c.estimator for c in plan.statistics} == {"ukf", "raw"}
    assert len({c.seed for c in plan.statistics}) >= 10  # issue 27, item 5


@pytest.mark.core
@pytest.mark.parametrize("doc, match", [
    ({**TINY, "held_out": [{"seed": 1000}]}, "are training cells too"),
    ({**TINY, "statistics": {"seeds": [1000]}, "training": [{"seed": 1000,
                                                              "estimator": "raw"}]},
     "are training cells too"),
    ({**TINY, "training": [{"controller": "dhsmc"}]}, "no controller axis"),
    ({**TINY, "trails": 3}, r"unknown key\(s\) \['trails'\]"),
    ({**TINY, "trials": 0}, "trials must be an integer >= 1"),
    ({**TINY, "training": [{"disturbance_joint": "leg4_knee"}]}, "disturbance_joint must be"),
])
def test_bad_plans_are_refused_naming_the_reason(doc, match):
    with pytest.raises(ValueError, match=match):
        parse_plan(doc)


# ---- the parametrisation and the objective ---------------------------------------------------

@pytest.mark.core
def test_trial_0_is_the_hand_tuned_gains_on_the_bound_they_were_made_with():
    """The hand-tuning rule is a point of every space: on the shipped ε (DISTURBANCE_BOUND)
    it gives config/{dhsmc,ismc,id}.yaml's dataclass defaults exactly."""
    for law, want in (("dhsmc", DhsmcConfig()), ("ismc", IsmcConfig()), ("id", IdConfig())):
        sp = _space(law)
        _same_config(sp.config(sp.hand_params()), want)


@pytest.mark.core
def test_bounds_come_from_the_control_period_and_the_motors():
    sp = _space("dhsmc", period=0.004)
    dims = {d.name: d for d in sp.dims}
    assert dims["lambda"].high == pytest.approx(0.2 / 0.004)
    assert dims["slope"].high == pytest.approx(0.5 / 0.004)
    assert dims["kappa"].low == 1.1 and dims["kappa"].high == pytest.approx(6 / 3)  # hip yaw
    assert _space("id", period=0.004).dims[0].high == pytest.approx(0.4 / 0.004)
    # a point of the space is a valid config whose switching gain is kappa x eps
    p = {**sp.hand_params(), "kappa": 1.9, "q": 3, "beta": 0.5}
    cfg = sp.config(p)
    np.testing.assert_allclose(cfg.k1, 1.9 * np.asarray(DISTURBANCE_BOUND))
    np.testing.assert_allclose(cfg.b * (1 / cfg.a) ** 3, 0.5)  # b s^q = beta at s = 1/a


def _result(key, kept, rmse, hf):
    return {"key": key, "lost": "" if kept else "a foot slipped", "cpu_s": 1.0,
            "metrics": {"kept_footing": kept, "base_xy_rmse_mm": rmse,
                        "torque_hf_power_nm2": hf, "torque_tv_per_s": 1.0}}


@pytest.mark.core
def test_the_objective_is_the_declared_one():
    budget = {"a": 2.0, "b": 2.0}
    ok = {"x-a": _result("x-a", True, 0.4, 1.0), "x-b": _result("x-b", True, 0.6, 1.0)}
    s = tune.score(ok, budget)
    assert s["objective"] == pytest.approx(0.5) and s["feasible"] and s["hf_ratio"] == 0.5
    loud = {k: _result(k, True, r["metrics"]["base_xy_rmse_mm"], 3.0) for k, r in ok.items()}
    s = tune.score(loud, budget)  # 1.5 times the budget: R x 1.5, not feasible
    assert s["objective"] == pytest.approx(0.5 * 1.5) and not s["feasible"]
    lost = {**ok, "x-b": _result("x-b", False, 9.0, 1.0)}
    s = tune.score(lost, budget)  # a lost cell: 100 mm, R over the kept cell only
    assert s["objective"] == pytest.approx(0.4 * 0.5 / 0.5 + 100.0) and s["lost"] == ["b"]
    s = tune.score({k: _result(k, False, 1.0, 1.0) for k in ok}, budget)
    assert s["objective"] == pytest.approx(100.0 + 200.0)


# ---- tiny studies on a real cluster ------------------------------------------------------------

@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                           dashboard_address=":0")
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


@pytest.fixture(scope="module")
def plan():
    return parse_plan(TINY)


class Logged:
    """run_cell, leaving one file per cell it runs in ``log_dir`` (the workers run a copy of
    this object). With ``fail_on`` (key, n), the n-th time it gets that cell it raises
    instead, once, as a worker that died for good would (the cell fails; the client stops
    mid-trial)."""

    def __init__(self, log_dir: Path, fail_on: tuple[str, int] | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.fail_on = fail_on

    def __call__(self, cell, base):
        if self.fail_on and cell.key == self.fail_on[0] and \
                len(list(self.log_dir.glob(f"{cell.key}.*.ran"))) == self.fail_on[1] - 1:
            try:
                fd = os.open(self.log_dir / "failed", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.close(fd)
                raise RuntimeError(f"worker died on {cell.key}")
        (self.log_dir / f"{cell.key}.{uuid.uuid4().hex[:6]}.ran").touch()
        return run_cell(cell, base)

    @property
    def keys(self) -> list[str]:
        return sorted(p.name.split(".")[0] for p in self.log_dir.glob("*.ran"))


def _tune(plan, out, client, cell_fn, **kw):
    return tune.tune(plan, CONFIG, out, client=client, laws=("dhsmc",), cell_fn=cell_fn,
                     echo=lambda s: None, evaluate=False, **kw)


def _trials(out):
    import optuna
    st = optuna.load_study(study_name=tune.study_name("dhsmc"), storage=tune.storage_url(out))
    return [(t.number, t.state.name, t.params, t.value) for t in st.trials], st


@pytest.fixture(scope="module")
def first(plan, client, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_a")
    fn = Logged(out / "log")
    _tune(plan, out, client, fn)
    return out, fn


@pytest.mark.timeout(HANG_S)
def test_a_tiny_study_is_reproducible_from_its_seed(first, plan, client, tmp_path):
    out_a, _ = first
    _tune(plan, tmp_path / "b", client, Logged(tmp_path / "log"))
    a, study_a = _trials(out_a)
    b, study_b = _trials(tmp_path / "b")
    assert len(a) == 3 and all(state == "COMPLETE" for _, state, _, _ in a)
    assert a == b  # numbers, parameters, objective values: bit for bit
    assert study_a.best_trial.number == study_b.best_trial.number
    assert study_a.best_value == study_b.best_value
    assert a[0][2] == tune.spaces(control_period_s=0.002, eps=[1.0] * 18, torque_nm=3.0,
                                  leg_torque_limits_nm=[6, 15, 10])["dhsmc"].hand_params()
    assert len({str(p) for _, _, p, _ in a}) == 3  # three different gains were tried
    attrs = study_a.user_attrs
    assert attrs["objective"] == tune.OBJECTIVE and attrs["constraints"] == tune.CONSTRAINTS
    assert attrs["training_cells"] == [c.key for c in plan.cells_for(plan.training, "dhsmc")]
    # the tuned file is the best feasible trial's (or the best's), read back exactly
    from tripod_controller.laws import load_law_params
    best, _ = tune.best_trial(study_a)
    sp = tune.spaces(control_period_s=0.002, eps=study_a.user_attrs["space"]["eps"],
                     torque_nm=3.0, leg_torque_limits_nm=[6, 15, 10])["dhsmc"]
    _same_config(load_law_params(out_a / "tuned" / "dhsmc.yaml"), sp.config(best.params))


@pytest.mark.timeout(HANG_S)
def test_tuning_never_runs_a_held_out_cell(first, plan):
    _, fn = first
    training = {c.key for law in ("dhsmc", "ismc") for c in plan.cells_for(plan.training, law)}
    held = {c.key for law in ("dhsmc", "ismc", "id") for c in plan.cells_for(plan.evaluation,
                                                                            law)}
    assert set(fn.keys) <= training
    assert not set(fn.keys) & held
    # the baseline (2 laws x 2 cells) and 3 trials x 2 cells: nothing else ran
    assert len(fn.keys) == 4 + 3 * 2


@pytest.mark.timeout(HANG_S)
def test_an_interrupted_tuning_resumes_into_the_same_study(first, plan, client, tmp_path):
    out_a, _ = first
    out = tmp_path / "c"
    victim = plan.cells_for(plan.training, "dhsmc")[1].key
    # the baseline and trial 0 run it, trial 1's run of it fails (its 3rd): the call ends
    # mid-trial, with trial 1 RUNNING in the database ...
    with pytest.raises(tune.TuneError, match="failed"):
        _tune(plan, out, client, Logged(tmp_path / "log1", fail_on=(victim, 3)))
    partial, _ = _trials(out)
    assert [s for _, s, _, _ in partial] == ["COMPLETE", "RUNNING"]
    # ... and the same command resumes it with its own parameters, then goes on
    resumed = Logged(tmp_path / "log2")
    _tune(plan, out, client, resumed)
    assert _trials(out)[0] == _trials(out_a)[0]
    # trial 1's finished cell was read back, not rerun, nor was the baseline: trial 1's
    # failed cell and trial 2's two ran
    assert len(resumed.keys) == 1 + 2


def test_the_best_trial_is_chosen_within_the_budget_every_law_gets():
    # a study interrupted one trial ahead of the others (the studies advance together, one
    # trial per law per round) is judged on the same number of trials as the others
    import optuna
    from optuna.distributions import FloatDistribution
    study = optuna.create_study(storage=None)
    dist = {"x": FloatDistribution(0.0, 1.0)}
    for value, feasible in ((3.0, True), (2.0, False), (1.0, True)):  # the best one last
        study.add_trial(optuna.trial.create_trial(params={"x": value / 4}, distributions=dist,
                                                  value=value,
                                                  user_attrs={"feasible": feasible}))
    assert tune.best_trial(study)[0].value == 1.0
    assert tune.best_trial(study, 2) == (study.trials[0], True)  # feasible beats a lower J
    assert tune.best_trial(study, 1)[0].number == 0
