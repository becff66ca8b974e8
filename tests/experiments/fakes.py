"""Hand-written run directories for the experiment tests: learner, evaluator and actor rows as a run logs them.

A module of its own (no test in it, no skip), shared by the report and archive tests.
"""

from __future__ import annotations

from pathlib import Path

from trail.config import load_config
from trail.launch.rundir import RunDir
from trail.telemetry.metrics import MetricsWriter

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
T0 = 1_700_000_000.0


def write_run(path: Path, config_name: str, successes: list[float], gap: float, stops: list[int], demos: str,
              overrides: list[str] | tuple[str, ...] = (), colour: float | None = None) -> None:  # fmt: skip
    """Learner rows every 10 steps, an evaluation every 20 (D on holdout demos `gap` below train), and one
    actor that restarts halfway (its counters go back to 0) and reports AES stop steps. With `colour`, the
    evaluations also carry issue 40's colour effects (`colour` on late training demos, twice it held out, a
    tenth of it on constraining frames) and the learner rows an AUC of 0.75."""
    run = RunDir(path)
    run.prepare()
    run.write_config(load_config(CONFIGS / config_name, overrides))
    steps = 20 * len(successes)
    end = {"complete": True, "reason": f"reached launch.max_learner_steps = {steps}", "learner_step": steps}
    run.write_state({"demos": {"train": demos, "holdout": None}, "end": end, "wall_seconds": 9.0})
    with MetricsWriter(run.metrics_file) as writer:
        for step in range(10, 20 * len(successes) + 1, 10):
            writer.write({"time": T0 + step, "role": "learner", "learner_step": step, "actor_steps": 50 * step,
                          "accuracy": 0.9, "constraint_accuracy": 0.5, "constraint_active_share": 1.0,
                          "constraint_logit_gap": 0.01, "constraint_expert_logit": -9.99,
                          "constraint_agent_logit": -10.0, "constraint_grad_norm": 0.005,
                          **({} if colour is None else {"constraint_auc": 0.75})})  # fmt: skip
        for i, success in enumerate(successes):
            writer.write({"time": T0 + 20 * i + 1, "role": "evaluator", "learner_step": 20 * i,
                          "eval_success": success, "eval_return": 50 * success, "d_train_demos": 0.8,
                          "d_holdout_demos": 0.8 - gap, **({} if colour is None else {
                              "late_demos_colour_effect": colour, "holdout_late_demos_colour_effect": 2 * colour,
                              "constraint_colour_effect": colour / 10})})  # fmt: skip
        half = len(stops) // 2
        writer.write({"time": T0, "role": "actor", "actor_id": 0, "actor_steps": 100, "episodes": 4,
                      "early_stops": half, "stop_steps": stops[:half]})  # fmt: skip
        writer.write({"time": T0 + 5, "role": "actor", "actor_id": 0, "actor_steps": 30, "episodes": 3,
                      "early_stops": len(stops) - half, "stop_steps": stops[half:]})  # fmt: skip
