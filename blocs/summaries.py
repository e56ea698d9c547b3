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


class Summaries(NamedTuple):
    fed: dict
    """tag -> float32 scalar placeholder for the Python-side numbers."""
    scalars: tf.Tensor
    """Serialized Summary with every scalar tag."""
    histograms: tf.Tensor
    """Serialized Summary with the policy variables, the sampled actions and the weights."""


def build_summaries(graph_scalars: dict, variables: list, actions: tf.Tensor, weights: tf.Tensor,
                    mask: tf.Tensor) -> Summaries:
    """``graph_scalars`` maps each of GRAPH_SCALARS to its tensor; actions/weights are histogrammed on real steps."""
    assert set(graph_scalars) == set(GRAPH_SCALARS), f"expected {GRAPH_SCALARS}, got {sorted(graph_scalars)}"
    with tf1.name_scope("summaries"):
        fed = {tag: tf1.placeholder(tf.float32, [], name=tag.replace("/", "_")) for tag in FED_SCALARS}
        values = {**fed, **graph_scalars}
        scalar_ops = [tf.raw_ops.ScalarSummary(tags=tag, values=values[tag], name=tag.replace("/", "_"))
                      for tag in SCALAR_TAGS]
        real = mask > 0
        histogram_values = {"policy/" + v.op.name.split("/", 1)[1]: v for v in variables}
        histogram_values["actions/sampled"] = tf.boolean_mask(actions, real, name="real_actions")
        histogram_values["weights/q_values"] = tf.boolean_mask(weights, real, name="real_weights")
        hist_ops = [tf.raw_ops.HistogramSummary(tag=tag, values=value, name=tag.replace("/", "_"))
                    for tag, value in histogram_values.items()]
        return Summaries(fed=fed, scalars=tf.raw_ops.MergeSummary(inputs=scalar_ops, name="scalars"),
                         histograms=tf.raw_ops.MergeSummary(inputs=hist_ops, name="histograms"))


def text_summary(tag: str, markdown: str) -> bytes:
    """A serialized text Summary (TensorBoard's Text tab renders the markdown), written once per run."""
    return text_plugin.text_pb(tag, markdown).SerializeToString()
