"""Summary ops in scope ``summaries`` with fixed tags, and the config as a TensorBoard text table.

``tf.compat.v1.summary.scalar`` prefixes the tag with the enclosing name scope; the raw summary ops take
the tag as given, so the tags are exactly the names listed here whatever the scope.
"""
from __future__ import annotations

from typing import NamedTuple

from tensorboard.plugins.text import summary as text_plugin

from blocs.tf1 import tf, tf1

# Tags computed in Python from the batch (fed), then the ones computed in the graph.
FED_SCALARS = (
    "returns/average", "returns/max", "returns/min", "returns/std",
    "episodes/length_average", "episodes/count", "time/env_steps_per_second",
)
GRAPH_SCALARS = ("loss/pseudo_loss", "policy/entropy", "gradients/global_norm")
SCALAR_TAGS = FED_SCALARS + GRAPH_SCALARS
"""The scalars of every run; a baseline adds some of BASELINE_SCALARS."""
BASELINE_SCALARS = ("baseline/value", "baseline/explained_variance", "loss/value")
"""``baseline/value``: mean b subtracted over the real steps (mean/optimal: b; value: V's mean);
``baseline/explained_variance`` and ``loss/value``: the value net before the epoch's fit (value only)."""


class Summaries(NamedTuple):
    fed: dict
    """tag -> float32 scalar placeholder for the Python-side numbers."""
    scalars: tf.Tensor
    """Serialized Summary with every scalar tag."""
    histograms: tf.Tensor
    """Serialized Summary with the policy variables, the sampled actions and the weights."""


def build_summaries(graph_scalars: dict, variables: list, actions: tf.Tensor, weights: tf.Tensor,
                    mask: tf.Tensor, extra_fed: tuple = (), extra_graph: dict | None = None,
                    extra_histograms: dict | None = None) -> Summaries:
    """``graph_scalars`` maps each of GRAPH_SCALARS to its tensor; actions/weights are histogrammed on real steps.

    ``extra_fed`` (tags fed from Python), ``extra_graph`` (tag -> tensor) and ``extra_histograms`` add tags of
    the optional blocs (a baseline's BASELINE_SCALARS); each tag exactly as given.
    """
    assert set(graph_scalars) == set(GRAPH_SCALARS), f"expected {GRAPH_SCALARS}, got {sorted(graph_scalars)}"
    extra_graph = dict(extra_graph or {})
    fed_tags = FED_SCALARS + tuple(extra_fed)
    tags = fed_tags + GRAPH_SCALARS + tuple(extra_graph)
    assert len(set(tags)) == len(tags), f"duplicate summary tags in {tags}"
    with tf1.name_scope("summaries"):
        fed = {tag: tf1.placeholder(tf.float32, [], name=tag.replace("/", "_")) for tag in fed_tags}
        values = {**fed, **graph_scalars, **extra_graph}
        scalar_ops = [tf.raw_ops.ScalarSummary(tags=tag, values=values[tag], name=tag.replace("/", "_"))
                      for tag in tags]
        real = mask > 0
        histogram_values = {"policy/" + v.op.name.split("/", 1)[1]: v for v in variables}
        histogram_values["actions/sampled"] = tf.boolean_mask(actions, real, name="real_actions")
        histogram_values["weights/q_values"] = tf.boolean_mask(weights, real, name="real_weights")
        histogram_values.update(extra_histograms or {})
        hist_ops = [tf.raw_ops.HistogramSummary(tag=tag, values=value, name=tag.replace("/", "_"))
                    for tag, value in histogram_values.items()]
        return Summaries(fed=fed, scalars=tf.raw_ops.MergeSummary(inputs=scalar_ops, name="scalars"),
                         histograms=tf.raw_ops.MergeSummary(inputs=hist_ops, name="histograms"))


def python_scalars(values: dict) -> bytes:
    """A serialized Summary of scalars computed in Python, tags exactly as given (for tools outside a graph)."""
    return tf1.Summary(value=[tf1.Summary.Value(tag=tag, simple_value=float(value))
                              for tag, value in values.items()]).SerializeToString()


def text_summary(tag: str, markdown: str) -> bytes:
    """A serialized text Summary (TensorBoard's Text tab renders the markdown), written once per run."""
    return text_plugin.text_pb(tag, markdown).SerializeToString()
