"""Adam train op in scope ``optimizer``, exposing the gradients' global norm."""
from __future__ import annotations

from typing import NamedTuple

from blocs.errors import numerics_message
from blocs.tf1 import tf, tf1


class TrainOp(NamedTuple):
    train_op: tf.Operation
    grad_norm: tf.Tensor
    """Global L2 norm of the gradient of the loss w.r.t. the variables, before the step."""


def adam_train_op(loss: tf.Tensor, variables: list, lr: float, gradients: list | None = None,
                  check_numerics: bool = False) -> TrainOp:
    """Adam on ``variables``; ``gradients`` (one per variable) replaces d loss / d variables when given.

    With ``check_numerics`` every gradient is checked for NaN/Inf, and no variable is updated unless all of
    them pass (the update waits for every check), so a bad step leaves the model as it was.
    """
    with tf1.variable_scope("optimizer"):
        opt = tf1.train.AdamOptimizer(learning_rate=lr, name="adam")
        if gradients is None:
            grads_and_vars = opt.compute_gradients(loss, var_list=variables)
        else:
            assert len(gradients) == len(variables), f"{len(gradients)} gradients for {len(variables)} variables"
            grads_and_vars = list(zip(gradients, variables))
        if check_numerics:
            checked = [tf.debugging.check_numerics(g, numerics_message("gradient/" + v.op.name)) for g, v in
                       grads_and_vars]
            with tf.control_dependencies(checked):
                grads_and_vars = [(tf.identity(g), v) for g, (_, v) in zip(checked, grads_and_vars)]
        grad_norm = tf.linalg.global_norm([g for g, _ in grads_and_vars], name="grad_norm")
        train_op = opt.apply_gradients(grads_and_vars, name="train_op")
    return TrainOp(train_op, grad_norm)
