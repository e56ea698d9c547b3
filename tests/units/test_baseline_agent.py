"""Every estimator through the agent end to end on CartPole: its tags in the event file, the value net learning."""
import numpy as np
import pytest

from agents.trainer import Trainer
from blocs.metrics import BASELINE_METRICS, SCALAR_TAGS
from tests.event_files import read_events, train_into

EXPECTED_TAGS = {
    "none": set(),
    "mean": {"baseline/value"},
    "optimal": {"baseline/value"},
    "value": {m.tag for m in BASELINE_METRICS},
}


@pytest.mark.parametrize("baseline, reward_to_go, leave_one_out, normalize", [
    ("none", True, False, True), ("mean", True, False, False), ("mean", False, True, True),
    ("optimal", False, False, False), ("optimal", True, True, False), ("value", True, False, False),
    ("value", False, False, True),
])
def test_each_estimator_trains_and_reports(tmp_path, small_config, baseline, reward_to_go, leave_one_out,
                                           normalize):
    config = small_config.replace(baseline=baseline, reward_to_go=reward_to_go, baseline_leave_one_out=leave_one_out,
                                  normalize_advantages=normalize)
    rows = train_into(str(tmp_path), config)
    graph_def, tags = read_events(str(tmp_path))
    scalar_tags = {tag for tag, values in tags.items() if values[0][1].HasField("simple_value")}
    assert scalar_tags == set(SCALAR_TAGS) | EXPECTED_TAGS[baseline]
    for tag in EXPECTED_TAGS[baseline]:
        values = [v.simple_value for _, v in tags[tag]]
        assert len(values) == config.epochs and np.all(np.isfinite(values)), (tag, values)
    nodes = {node.name for node in graph_def.node}
    assert ("baseline/b" in nodes) == (baseline == "optimal")
    assert ("value/predictions" in nodes) == (baseline == "value")
    assert all(np.isfinite(r["grad_norm"]) and r["grad_norm"] > 0 for r in rows)
    if baseline == "mean":  # b is the batch's average, so about the average return on CartPole at the start
        assert 0 < rows[0]["baseline_value"] < 2 * rows[0]["return_mean"]


def test_mean_baseline_value_tag_is_the_subtracted_average(small_config):
    config = small_config.replace(baseline="mean", reward_to_go=False)
    with Trainer(config) as trainer:
        rows = trainer.train(epochs=1)
    # Full return, in-batch mean: b is the average return, on every step.
    assert rows[0]["baseline_value"] == pytest.approx(rows[0]["return_mean"])


def test_value_baseline_learns_on_cartpole(small_config):
    """Explained variance of V before each epoch's fit rises from about 0 as it is fitted epoch after epoch.

    Measured (seed 7): 0.00 at epoch 0, 0.2-0.45 from epoch 4 on; the value loss falls from ~410 to ~130.
    The return of a near-random CartPole policy is noisy given the state, which caps the explained variance.
    """
    config = small_config.replace(baseline="value", epochs=12, batch_size=1000, lr=1e-3, value_iters=25)
    with Trainer(config) as trainer:
        rows = trainer.train()
    explained = [r["explained_variance"] for r in rows]
    losses = [r["value_loss"] for r in rows]
    assert abs(explained[0]) < 0.1  # an untrained V explains nothing
    assert np.mean(explained[-4:]) > 0.15, explained
    assert np.mean(losses[-4:]) < 0.6 * losses[0], losses
