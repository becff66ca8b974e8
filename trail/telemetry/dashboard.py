"""The Rerun blueprints: one run laid out for "is the discriminator cheating?", and a comparison of runs.

One run: every mean D(s) in one plot (expert and agent batches, constraining sets, training and held-out
demos, the evaluator's own frames: a D that scores held-out demos like agent frames has latched onto
something other than the task), beside the evaluation episode's frames, saliency and per-frame D(s);
losses, rewards and throughput below.
"""

from __future__ import annotations

import rerun.blueprint as rrb

COMPARED = (  # (entity, title): one view per entity in the comparison, one line per run
    ("eval/success", "Evaluation success"),
    ("eval/return", "Evaluation return"),
    ("discriminator/scores/expert_batch", "D(s) on expert batches"),
    ("discriminator/scores/agent_batch", "D(s) on agent batches"),
    ("discriminator/scores/holdout_demos", "D(s) on held-out demos"),
    ("discriminator/scores/eval_agent", "D(s) on evaluation frames"),
    ("discriminator/scores/constraint_expert", "D(s) on the expert constraining set"),
    ("discriminator/scores/constraint_agent", "D(s) on the agent constraining set"),
    ("throughput/env_steps_per_s", "Env steps/s"),
)


def blueprint() -> rrb.Blueprint:
    """The single-run dashboard."""
    scores = rrb.TimeSeriesView(
        origin="discriminator/scores", name="Is the discriminator cheating? Mean D(s) per set",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftBottom),
    )  # fmt: skip
    discriminator = rrb.Vertical(
        rrb.TimeSeriesView(origin="eval", name="Evaluation return and success"),
        rrb.TimeSeriesView(origin="discriminator/accuracy", name="Discriminator accuracy"),
        # Accuracy alone hides the trivial state (both sets at one bound: active, gap ~0, no gradient).
        rrb.TimeSeriesView(origin="discriminator/constraint", name="TRAIL constraint: active, logits, gradient"),
        # With demos in another body: D on late demo frames replayed in the agent's body over as recorded.
        rrb.TimeSeriesView(origin="discriminator/reliance_ratio", name="Reliance ratio (agent body / recorded)"),
        # The same frames' logit as recorded minus in the agent's body: where the agent's reward is decided (late
        # demo frames) and where the constraint acts (its constraining frames).
        rrb.TimeSeriesView(origin="discriminator/colour_effect", name="Colour effect (logit recorded - agent body)"),
    )
    episode = rrb.Vertical(
        rrb.Spatial2DView(origin="eval/episode/frames", name="Evaluation episode: frames, D(s), saliency"),
        rrb.Horizontal(
            rrb.BarChartView(origin="eval/episode/d_score", name="D(s) per frame"),
            rrb.BarChartView(origin="eval/episode/reward", name="Env reward per step"),
        ),
        rrb.Horizontal(
            rrb.Spatial2DView(origin="constraint/expert", name="Expert constraining set"),
            rrb.Spatial2DView(origin="constraint/agent", name="Agent constraining set"),
        ),
    )
    training = rrb.Horizontal(
        rrb.TimeSeriesView(origin="loss", name="Losses"),
        rrb.TimeSeriesView(origin="reward", name="Imitation reward"),
        rrb.TimeSeriesView(origin="critic", name="Q"),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="throughput", name="Throughput"),
            rrb.TimeSeriesView(origin="replay", name="Replay"),
            rrb.TimeSeriesView(origin="actors", name="Actors"),
        ),
    )
    layout = rrb.Vertical(rrb.Horizontal(scores, discriminator, episode, column_shares=[2, 1, 2]), training,
                          row_shares=[3, 1])  # fmt: skip
    return rrb.Blueprint(layout, rrb.TimePanel(timeline="learner_step"), collapse_panels=True)


def comparison_blueprint() -> rrb.Blueprint:
    """Several runs in one recording (entities `<entity>/<run>`): one view per metric, one line per run."""
    views = [rrb.TimeSeriesView(origin=entity, name=title) for entity, title in COMPARED]
    return rrb.Blueprint(rrb.Grid(*views), rrb.TimePanel(timeline="actor_steps"), collapse_panels=True)
