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
        hist_ops = [tf.raw_ops.HistogramSummary(tag="policy/" + v.op.name.split("/", 1)[1], values=v)
                    for v in variables]
        hist_ops.append(tf.raw_ops.HistogramSummary(tag="actions/sampled", values=tf.boolean_mask(actions, real)))
        hist_ops.append(tf.raw_ops.HistogramSummary(tag="weights/q_values", values=tf.boolean_mask(weights, real)))
        return Summaries(fed=fed, scalars=tf1.summary.merge(scalar_ops, name="scalars"),
                         histograms=tf1.summary.merge(hist_ops, name="histograms"))


def text_summary(tag: str, markdown: str):
    """A text Summary proto (TensorBoard's Text tab renders the markdown), written once per run."""
    return text_plugin.pb(tag, markdown)
