"""The gradient-variance lab: ``python -m experiments.variance``.

Trains a policy for K epochs (or not: K = 0), freezes it, draws M independent batches from it, and computes
every estimator's policy-gradient vector on the same batch (a paired comparison). For each estimator it
reports the mean gradient norm, the total variance (trace of the covariance over the M batches) and its
ratio to the ``full`` estimator, whether its mean differs from ``full``'s (paired differences with their
standard errors), and the cosine between the mean gradients. Files: ``variance.csv``, ``variance.json``,
``variance.png`` and TensorBoard scalars (one run per estimator) in ``--out``.

Every gradient here is the essay's estimate (1/N) sum_i sum_t grad log pi(a_t|s_t) w_it over the N
trajectories of a batch; training divides by the number of steps instead, a positive per-batch scale.
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
from typing import NamedTuple, Sequence

import numpy as np

from blocs.errors import UsageError
from experiments.cli import ArgumentParser, add_config_arguments, config_from_args, display_path, int_list, \
    run_main_interruptible

"""Exit code after Ctrl-C (128 + SIGINT), as the shell reports it."""
PROG = "python -m experiments.variance"
REFERENCE = "full"
WEIGHTS = {"full": False, "rtg": True}
"""Estimator prefix -> reward_to_go."""
BASELINE_NAMES = ("mean", "mean-loo", "optimal", "optimal-loo", "value")
"""The lab's own estimators; any other baseline (a ``package.module:factory`` or a registered one) that acts
on the weights is measured through its :class:`blocs.baselines.Baseline` interface."""
LAB_BASELINES = ("none", "mean", "optimal", "value")
DEFAULT_ESTIMATORS = ("full,rtg,full+mean,full+mean-loo,rtg+mean,full+optimal,full+optimal-loo,rtg+optimal,"
                      "rtg+value")
DEFAULT_TRAIN_EPOCHS = (0, 10)
DEFAULT_BATCHES = 300
DEFAULT_VALUE_WARMUP = 5
BOOTSTRAP = 300
"""Bootstrap resamples of the M batches for the variance ratio's error bars."""
Z_MOVED = 3.0
"""|z| beyond which the shift along the mean gradient counts as a moved mean (two-sided p ~ 0.003)."""
P_MOVED = 0.003
"""Bonferroni-corrected p-value of the largest per-component |z| below which the mean counts as moved."""
MIN_BATCHES_FOR_NORMAL = 30
"""Below this many batches the normal approximation of the z-scores is rough; the lab says so."""


class Estimator(NamedTuple):
    name: str
    reward_to_go: bool
    baseline: str
    """none, mean, optimal, value, or the name of a plug-in baseline."""
    leave_one_out: bool


def is_plug_in(baseline: str) -> bool:
    """A baseline the lab reaches through the plug-in interface: a user's, or a registered one of its own."""
    from blocs.baselines.registry import REGISTRY, is_reference

    return is_reference(baseline) or (baseline in REGISTRY and baseline not in LAB_BASELINES)


def parse_estimators(text: str) -> list[Estimator]:
    """``"full,rtg+value"`` -> estimators; ``full`` (the reference) is always first, whether listed or not."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise UsageError("--estimators is empty; list some, e.g. full,rtg,rtg+mean")
    out = []
    for name in [REFERENCE] + [n for n in names if n != REFERENCE]:
        weights, _, baseline = name.partition("+")
        if weights not in WEIGHTS or (baseline and baseline not in BASELINE_NAMES and not is_plug_in(baseline)):
            raise UsageError(f"unknown estimator {name!r}; use full or rtg, optionally followed by "
                             f"+{', +'.join(BASELINE_NAMES)} or +package.module:factory (e.g. rtg+value)")
        if any(e.name == name for e in out):
            continue
        if is_plug_in(baseline):
            out.append(Estimator(name, WEIGHTS[weights], baseline, False))
            continue
        base, _, loo = (baseline or "none").partition("-")
        out.append(Estimator(name, WEIGHTS[weights], base, loo == "loo"))
    return out


# --- statistics (numpy only) -----------------------------------------------------------------------------------

def _normal_two_sided_p(z: float) -> float:
    return math.erfc(abs(z) / math.sqrt(2.0))


def variance_statistics(samples: dict, reference: str = REFERENCE, bootstrap: int = BOOTSTRAP,
                        seed: int = 0) -> dict:
    """Per estimator, from ``samples[name]`` = [M, P] gradient vectors on the same M batches (row m = batch m):
    the mean norm, the norm of the mean, the total variance (trace of the covariance over the batches), its
    ratio to the reference's with a paired bootstrap (the same resampled batches for both) standard error and
    95% interval, and the cosine between the mean gradient and the reference's."""
    ref = np.asarray(samples[reference], np.float64)
    m = ref.shape[0]
    resamples = np.random.default_rng(seed).integers(0, m, size=(bootstrap, m))
    ref_var = ref.var(axis=0, ddof=1).sum()
    ref_boot = np.array([ref[idx].var(axis=0, ddof=1).sum() for idx in resamples])
    ref_mean = ref.mean(axis=0)
    out = {}
    for name, x in samples.items():
        x = np.asarray(x, np.float64)
        mean = x.mean(axis=0)
        total_var = x.var(axis=0, ddof=1).sum()
        boot = np.array([x[idx].var(axis=0, ddof=1).sum() for idx in resamples]) / ref_boot
        norms = np.linalg.norm(mean) * np.linalg.norm(ref_mean)
        out[name] = {
            "batches": m, "parameters": int(x.shape[1]),
            "mean_norm": float(np.linalg.norm(x, axis=1).mean()), "norm_of_mean": float(np.linalg.norm(mean)),
            "total_variance": float(total_var), "variance_ratio": float(total_var / ref_var),
            "variance_ratio_se": float(boot.std(ddof=1)),
            "variance_ratio_low": float(np.percentile(boot, 2.5)),
            "variance_ratio_high": float(np.percentile(boot, 97.5)),
            "cosine": float(mean @ ref_mean / norms) if norms > 0 else float("nan"),
        }
    return out


BIAS_KEYS = ("shift", "shift_se", "z_along", "max_abs_z", "p_bonferroni", "fraction_abs_z_over_1.96", "moved")


def bias_statistics(samples: dict, reference: str) -> dict:
    """Did each estimator's mean move away from an unbiased ``reference``'s? Paired differences
    d_m = x_m - reference_m over the same M batches, whose mean is the estimator's bias:

    - per component, z = mean(d) / se(d); ``max_abs_z`` with its Bonferroni-corrected p-value (valid whatever
      the correlation between components; normal approximation), and the fraction of |z| > 1.96 (about 0.05
      when nothing moved);
    - ``shift``: the mean of d projected on the direction u of the reference's mean gradient, as a fraction
      of the reference's mean along u (an O(1/N) shrink of the gradient shows here as about -1/N), with its
      standard error and z-score ``z_along``. u is estimated from the even batches and the test uses the odd
      ones, so u does not depend on the differences it tests;
    - ``moved``: |z_along| > Z_MOVED or the Bonferroni p < P_MOVED.
    The reference itself (d = 0) gets NaN statistics and moved = False.
    """
    ref = np.asarray(samples[reference], np.float64)
    m = ref.shape[0]
    u = ref[0::2].mean(axis=0)
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 0 else u
    ref_along = (ref[1::2] @ u).mean()
    out = {}
    for name, x in samples.items():
        d = np.asarray(x, np.float64) - ref
        d_mean, d_se = d.mean(axis=0), d.std(axis=0, ddof=1) / math.sqrt(m)
        live = d_se > 0
        z = d_mean[live] / d_se[live]
        s = d[1::2] @ u
        s_se = s.std(ddof=1) / math.sqrt(len(s)) if len(s) > 1 else 0.0
        if not z.size or s_se == 0 or ref_along == 0:
            out[name] = {key: float("nan") for key in BIAS_KEYS} | {"moved": False}
            continue
        max_abs_z = float(np.abs(z).max())
        p_bonferroni = min(1.0, z.size * _normal_two_sided_p(max_abs_z))
        z_along = float(s.mean() / s_se)
        out[name] = {"shift": float(s.mean() / ref_along), "shift_se": float(s_se / abs(ref_along)),
                     "z_along": z_along, "max_abs_z": max_abs_z, "p_bonferroni": p_bonferroni,
                     "fraction_abs_z_over_1.96": float(np.mean(np.abs(z) > 1.96)),
                     "moved": bool(abs(z_along) > Z_MOVED or p_bonferroni < P_MOVED)}
    return out


def is_unbiased(estimator: Estimator) -> bool:
    """Exactly unbiased: no baseline, a leave-one-out one, or V fitted only on earlier batches (a plug-in
    baseline is not known to be)."""
    return estimator.baseline in ("none", "value") or estimator.leave_one_out


def lab_rows(samples: dict, estimators: Sequence[Estimator], seed: int = 0) -> tuple[str, list[dict]]:
    """The unbiased reference (the exactly unbiased estimator of lowest total variance) and one row per
    estimator: variance statistics against ``full``, bias statistics against ``full`` (``*_vs_full``) and
    against the unbiased reference (``*_vs_ref``), which is far more sensitive when it has low variance."""
    variance = variance_statistics(samples, seed=seed)
    unbiased = min((e.name for e in estimators if is_unbiased(e)), key=lambda n: variance[n]["total_variance"])
    vs_full, vs_ref = bias_statistics(samples, REFERENCE), bias_statistics(samples, unbiased)
    rows = []
    for e in estimators:
        row = {"estimator": e.name, "unbiased": is_unbiased(e), "bias_reference": unbiased, **variance[e.name]}
        row.update({f"{key}_vs_full": value for key, value in vs_full[e.name].items()})
        row.update({f"{key}_vs_ref": value for key, value in vs_ref[e.name].items()})
        rows.append(row)
    return unbiased, rows


# --- the graph side: every estimator's gradient on one batch ------------------------------------------------------

class GradientLab:
    """Adds the estimators' gradient ops to a trained agent's graph and evaluates them on batches.

    The optimal baselines are the agent's own bloc (:func:`blocs.baselines.optimal.optimal_baseline`); the
    value baseline is the agent's value net if it was trained with one, else a fresh one in scope ``value``.
    """

    def __init__(self, agent, estimators: Sequence[Estimator]):
        from blocs.baselines.optimal import optimal_baseline
        from blocs.baselines.value import ValueBaseline, value_function
        from blocs.tf1 import tf1

        self.agent = agent
        self.estimators = list(estimators)
        config = agent.config
        policy, rows, inputs = agent.net.policy, agent.net.rows, agent.net.inputs
        observations = agent.net.observations
        with agent.graph.as_default():
            self.optimal = {loo: optimal_baseline(policy.layers, policy.logp, inputs.mask, inputs.q_values,
                                                  policy.variables, leave_one_out=loo, rows=rows)
                            for loo in sorted({e.leave_one_out for e in self.estimators if e.baseline == "optimal"})}
            # Sum_i G_i for the fed weights: any optimal bloc has it; build one if none was asked for.
            self.sums = next(iter(self.optimal.values()), None) or optimal_baseline(
                policy.layers, policy.logp, inputs.mask, inputs.q_values, policy.variables, rows=rows)
            self.value = agent.baseline.net if isinstance(agent.baseline, ValueBaseline) else None
            if self.value is None and any(e.baseline == "value" for e in self.estimators):
                before = set(tf1.global_variables())
                self.value = value_function(inputs.obs, inputs.mask, config.value_hidden_sizes, config.activation,
                                            config.value_lr, features=observations)
                agent.session.run(tf1.variables_initializer([v for v in tf1.global_variables() if v not in before]))
            self.plug_ins = {e.name: self._plug_in(e) for e in self.estimators if is_plug_in(e.baseline)}

    def _plug_in(self, estimator: Estimator):
        """The estimator's baseline through :class:`blocs.baselines.Baseline`: built, initialised, started."""
        from blocs.baselines import PolicyGraph, make_baseline
        from blocs.tf1 import tf1

        agent = self.agent
        config = agent.config.replace(baseline=estimator.baseline, reward_to_go=estimator.reward_to_go,
                                      baseline_leave_one_out=False, normalize_advantages=False)
        baseline = make_baseline(config)
        if baseline.acts_on_gradient:
            raise UsageError(f"estimator {estimator.name!r}: the lab measures baselines that act on the weights; "
                             f"{estimator.baseline!r} acts on the gradient")
        before = set(tf1.global_variables())
        net = agent.net
        baseline.build(PolicyGraph(net.inputs, net.observations, net.policy, net.rows, net.loss))
        agent.session.run(tf1.variables_initializer([v for v in tf1.global_variables() if v not in before]))
        baseline.start(agent.session)
        return baseline

    def after_batch(self, batch) -> None:
        """Let the plug-in baselines learn from ``batch`` (after its gradients were computed)."""
        for baseline in self.plug_ins.values():
            baseline.after_update(batch)

    @property
    def uses_value(self) -> bool:
        return any(e.baseline == "value" for e in self.estimators)

    def _weights(self, estimator: Estimator, batch, raw: dict, values):
        from blocs.baselines.mean import mean_baseline

        w = raw[estimator.reward_to_go]
        if estimator.baseline == "mean":
            w = mean_baseline(w, batch, not estimator.reward_to_go, estimator.leave_one_out)
        elif estimator.baseline == "value":
            w = w - values * batch.mask
        elif estimator.name in self.plug_ins:
            w = self.plug_ins[estimator.name].weights(w, batch)
        return w.astype(np.float32)

    def gradients(self, batch) -> dict:
        """{estimator name: [P] float64 gradient of J estimated on ``batch``} (ascent direction, 1/N scaling)."""
        from blocs import returns

        agent, cfg = self.agent, self.agent.config
        raw = {rtg: returns.weights(batch.rew, batch.mask, cfg.gamma, rtg) for rtg in (False, True)}
        values = agent.session.run(self.value.predictions, self.value.feed(batch)) if self.uses_value else None
        out = {}
        # One run per distinct weights array; the optimal baselines are fed the raw weights.
        groups: dict = {}
        for e in self.estimators:
            weights_side = ("none", False) if e.baseline == "optimal" else (e.baseline, e.leave_one_out)
            groups.setdefault((e.reward_to_go,) + weights_side, []).append(e)
        for members in groups.values():
            w = self._weights(members[0], batch, raw, values)
            fetches = {"plain": self.sums.weighted_sum}
            for e in members:
                if e.baseline == "optimal":
                    fetches[e.name] = self.optimal[e.leave_one_out].estimate_sum
            feed = agent.net.inputs.feed(batch, w)
            result = agent.session.run(fetches, feed)
            for e in members:
                out[e.name] = result[e.name if e.baseline == "optimal" else "plain"] / batch.num_trajectories
        return out

    def fit_value(self, batch) -> float:
        """Fit the value net on ``batch`` (after its gradients were computed); returns the explained variance
        of the predictions made before the fit."""
        agent = self.agent
        from blocs import returns

        targets = returns.reward_to_go(batch.rew, batch.mask, agent.config.gamma).astype(np.float32)
        feed = self.value.feed(batch, targets)
        explained = float(agent.session.run(self.value.explained_variance, feed))
        for _ in range(agent.config.value_iters):
            agent.session.run(self.value.fit_op, feed)
        return explained


# --- output ---------------------------------------------------------------------------------------------------------

CSV_COLUMNS = (("train_epochs", "estimator", "unbiased", "return_mean", "trajectories_mean", "batches",
                "parameters", "mean_norm", "norm_of_mean", "total_variance", "variance_ratio", "variance_ratio_se",
                "variance_ratio_low", "variance_ratio_high", "cosine", "bias_reference")
               + tuple(f"{key}_vs_ref" for key in BIAS_KEYS) + tuple(f"{key}_vs_full" for key in BIAS_KEYS)
               + ("value_explained_variance",))

TABLE_COLUMNS = (  # (key, header, width, format)
    ("estimator", "estimator", 16, "s"), ("mean_norm", "mean |g|", 8, ".3g"),
    ("total_variance", "total var", 9, ".4g"), ("variance_ratio", "var/full", 8, ".3f"),
    ("variance_ratio_se", "+-", 5, ".3f"), ("cosine", "cos", 5, ".3f"),
    ("shift_vs_ref", "shift", 7, ".2%"), ("shift_se_vs_ref", "+-", 6, ".2%"), ("z_along_vs_ref", "z", 5, ".1f"),
    ("p_bonferroni_vs_ref", "p_bonf", 7, ".2g"), ("moved_vs_ref", "moved", 5, "s"),
    ("z_along_vs_full", "z full", 6, ".1f"), ("moved_vs_full", "moved", 5, "s"),
)


def format_table(rows: Sequence[dict]) -> str:
    """The aligned console table: variance against ``full``, then the bias check against the unbiased
    reference (shift along the gradient, its z, the per-component Bonferroni p, the verdict) and against
    ``full`` (z and verdict)."""
    header = "  ".join(f"{head:<{w}}" if key == "estimator" else f"{head:>{w}}" for key, head, w, _ in TABLE_COLUMNS)
    lines = [header, "-" * len(header)]
    for row in rows:
        cells = []
        for key, _, width, fmt in TABLE_COLUMNS:
            value = row[key]
            if key.startswith("moved"):
                reference = row["bias_reference"] if key.endswith("_ref") else REFERENCE
                text = "-" if row["estimator"] == reference else ("yes" if value else "no")
                cells.append(f"{text:>{width}}")
            elif key == "estimator":
                cells.append(f"{value + ('' if row['unbiased'] else ' *'):<{width}}")
            elif isinstance(value, float) and math.isnan(value):
                cells.append(f"{'-':>{width}}")
            else:
                cells.append(f"{value:>{width}{fmt}}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def write_csv(path: str, rows: Sequence[dict]) -> None:
    import csv

    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for row in rows:
            writer.writerow([repr(row[c]) if isinstance(row[c], float) else row[c] for c in CSV_COLUMNS])


def plot(path: str, rows: Sequence[dict], title: str) -> None:
    """Variance ratio to ``full`` per estimator (log scale), one bar group per K, bootstrap 95% intervals."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = sorted({r["train_epochs"] for r in rows})
    names = list(dict.fromkeys(r["estimator"] for r in rows))
    width = 0.8 / len(epochs)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.0 * len(names) + 2), 4.5))
    for j, k in enumerate(epochs):
        by_name = {r["estimator"]: r for r in rows if r["train_epochs"] == k}
        xs = [i + (j - (len(epochs) - 1) / 2) * width for i, name in enumerate(names) if name in by_name]
        picked = [by_name[name] for name in names if name in by_name]
        heights = [r["variance_ratio"] for r in picked]
        errors = [[r["variance_ratio"] - r["variance_ratio_low"] for r in picked],
                  [r["variance_ratio_high"] - r["variance_ratio"] for r in picked]]
        ax.bar(xs, heights, width, yerr=errors, capsize=3, label=f"K = {k} training epochs")
    ax.axhline(1.0, color="black", linewidth=0.8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=30, ha="right")
    ax.set_ylabel("total variance / total variance of full")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tensorboard_scalars(row: dict) -> dict:
    return {"variance/total": row["total_variance"], "variance/ratio_to_full": row["variance_ratio"],
            "gradient/mean_norm": row["mean_norm"], "gradient/cosine_to_full": row["cosine"],
            "bias/shift_along_gradient": 0.0 if math.isnan(row["shift_vs_ref"]) else row["shift_vs_ref"],
            "bias/z_along_gradient": 0.0 if math.isnan(row["z_along_vs_ref"]) else row["z_along_vs_ref"],
            "returns/average": row["return_mean"]}


# --- the command ----------------------------------------------------------------------------------------------

def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="Measure the variance and bias of policy-gradient estimators on "
                                              "the same batches from a frozen policy.")
    add_config_arguments(p, exclude=("epochs", "name"))  # the lab trains for --train-epochs; its name is fixed
    p.add_argument("--train-epochs", type=int_list, default=DEFAULT_TRAIN_EPOCHS, metavar="K[,K...]",
                   help="epochs of training before freezing the policy; several values measure at each "
                        "(training continues between them); default: 0,10")
    p.add_argument("--batches", type=int, default=DEFAULT_BATCHES, metavar="M",
                   help=f"independent batches drawn from the frozen policy (default: {DEFAULT_BATCHES})")
    p.add_argument("--estimators", default=DEFAULT_ESTIMATORS, metavar="LIST",
                   help="comma-separated: full or rtg, optionally +mean, +mean-loo, +optimal, +optimal-loo or "
                        "+value; full (the reference) is always measured; default: " + DEFAULT_ESTIMATORS)
    p.add_argument("--value-warmup", type=int, default=DEFAULT_VALUE_WARMUP, metavar="W",
                   help="batches the value net is fitted on before the measured ones (default: "
                        f"{DEFAULT_VALUE_WARMUP}); it is then fitted on each batch after its gradients")
    p.add_argument("--out", metavar="DIR", help="output folder (default: tb_logs/variance/<date-time>-seed<S>); "
                                                "must not already hold a lab's results")
    return p


def check_args(args) -> None:
    if not args.train_epochs or any(k < 0 for k in args.train_epochs) or list(args.train_epochs) != sorted(
            set(args.train_epochs)):
        raise UsageError(f"invalid --train-epochs {','.join(map(str, args.train_epochs))}: "
                         "must be increasing integers >= 0, e.g. 0,10")
    if args.batches < 2:
        raise UsageError(f"invalid --batches {args.batches}: must be >= 2 (a variance needs two batches)")
    if args.value_warmup < 0:
        raise UsageError(f"invalid --value-warmup {args.value_warmup}: must be >= 0")


def output_dir(args, config) -> str:
    """Make the output folder; only once the results are there to write, so a stopped lab leaves none."""
    from experiments import runs

    if args.out is None:
        return runs.create_run_dir("tb_logs", "variance", runs.default_run_name(config))
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create --out folder {args.out!r}: {exc.strerror}") from None
    return args.out


def check_out(out: str | None) -> None:
    """Refuse, before any work, an ``--out`` that cannot become a folder (under a file, a read-only place)."""
    import tempfile

    folder = os.path.abspath(out if out is not None else "tb_logs")
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise UsageError(f"cannot create --out folder {out!r}: {folder!r} is a file")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UsageError(f"cannot create --out folder {out!r}: {folder!r} is not writable ({exc.strerror})") \
            from None


def print_k(k: int, picked: Sequence[dict], uses_value: bool) -> None:
    """The table of one K, with the frozen policy's return, the batch size in trajectories and the value fit."""
    first = picked[0]
    print(f"\nK = {k}: frozen policy's batch mean return {first['return_mean']:.1f}, "
          f"{first['trajectories_mean']:.1f} trajectories per batch (1/N = {1 / first['trajectories_mean']:.2%})"
          + (f", value net explained variance {first['value_explained_variance']:.3f}" if uses_value else ""))
    print(f"bias checked against {first['bias_reference']} (the exactly unbiased estimator of lowest "
          f"variance); * = baseline estimated from the same batch")
    print(format_table(picked), flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_args(args)
    estimators = parse_estimators(args.estimators)
    config = config_from_args(args).replace(name="variance")
    if args.out is not None and os.path.exists(os.path.join(args.out, "variance.csv")):
        raise UsageError(f"{args.out!r} already holds variance.csv; choose another --out")

    from agents import Trainer
    from blocs.envs import make_vector_env
    from blocs.logger import TensorBoardWriter
    from blocs.summaries import python_scalars

    check_out(args.out)
    env = make_vector_env(config.env_id, config.num_envs)
    trainer = Trainer(config, env=env)
    print(f"measuring {', '.join(e.name for e in estimators)} on {config.env_id}; the results are written at the "
          f"end", flush=True)
    rows, lab = measure(args, config, trainer, estimators)  # Ctrl-C here: see entry()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the results are written whole (a few seconds)
    try:
        out_dir = output_dir(args, config)
        write_results(args, argv, config, estimators, rows, out_dir, python_scalars, TensorBoardWriter)
    finally:
        signal.signal(signal.SIGINT, previous)
    report(args, rows, lab, estimators, out_dir)
    return 0


def measure(args, config, trainer, estimators) -> tuple[list, "GradientLab"]:
    """Train to each ``--train-epochs`` value and measure the estimators there; the rows and the lab."""
    from tqdm import tqdm

    agent = trainer.agent
    lab = GradientLab(agent, estimators)
    rows = []
    try:
        for k in args.train_epochs:
            if k > trainer.epoch:
                trained = trainer.train(epochs=k)
                print(f"trained to epoch {k}: batch mean return {trained[-1]['return_mean']:.1f}")
            samples = {e.name: [] for e in estimators}
            returns_seen, trajectories, explained = [], [], []
            total = args.batches + (args.value_warmup if lab.uses_value else 0)
            with tqdm(total=total, desc=f"K={k} sampling", unit="batch", file=sys.stderr, leave=False,
                      disable=None) as bar:
                for i in range(total):
                    batch = trainer.collector.collect(agent.act, config.batch_size)
                    measured = i >= total - args.batches
                    if measured:
                        for name, grad in lab.gradients(batch).items():
                            samples[name].append(grad)
                        returns_seen.append(batch.returns.mean())
                        trajectories.append(batch.num_trajectories)
                    lab.after_batch(batch)
                    if lab.uses_value:
                        ev = lab.fit_value(batch)
                        if measured:
                            explained.append(ev)
                    bar.update(1)
            _, measured_rows = lab_rows({name: np.stack(v) for name, v in samples.items()}, estimators,
                                        seed=config.seed)
            picked = [{"train_epochs": k, "return_mean": float(np.mean(returns_seen)),
                       "trajectories_mean": float(np.mean(trajectories)), **row,
                       "value_explained_variance": float(np.mean(explained)) if explained else float("nan")}
                      for row in measured_rows]
            rows += picked
            print_k(k, picked, lab.uses_value)  # as soon as it is measured, before training to the next K
    finally:
        trainer.close()
    return rows, lab


def write_results(args, argv, config, estimators, rows, out_dir, python_scalars, TensorBoardWriter) -> None:
    write_csv(os.path.join(out_dir, "variance.csv"), rows)
    with open(os.path.join(out_dir, "variance.json"), "w", encoding="utf-8") as f:
        json.dump({"command": " ".join([PROG] + (sys.argv[1:] if argv is None else list(argv))),
                   "config": config.to_dict(), "train_epochs": list(args.train_epochs), "batches": args.batches,
                   "value_warmup": args.value_warmup, "estimators": [e.name for e in estimators],
                   "rows": [{key: None if isinstance(value, float) and math.isnan(value) else value
                             for key, value in row.items()} for row in rows]},
                  f, indent=2, allow_nan=False)
    title = (f"{config.env_id}, batches of >= {config.batch_size} steps, M = {args.batches}, seed {config.seed}; "
             f"bars: bootstrap 95%")
    plot(os.path.join(out_dir, "variance.png"), rows, title)
    for e in estimators:
        writer = TensorBoardWriter(os.path.join(out_dir, e.name))
        for row in rows:
            if row["estimator"] == e.name:
                writer({"epoch": row["train_epochs"]}, [python_scalars(tensorboard_scalars(row))])
        writer.close()


def report(args, rows, lab, estimators, out_dir) -> None:
    if args.batches < MIN_BATCHES_FOR_NORMAL:
        print(f"note: with fewer than {MIN_BATCHES_FOR_NORMAL} batches the z-scores' normal approximation is rough")
    print(f"\nwrote {', '.join(['variance.csv', 'variance.json', 'variance.png'])} and TensorBoard runs to "
          f"{display_path(out_dir)}")


def entry(argv: list[str] | None = None) -> int:
    """The command, with Ctrl-C before the results are written ending it in one line (exit 130)."""
    return run_main_interruptible(main, argv, PROG, "nothing was written")


if __name__ == "__main__":
    sys.exit(entry())
