"""Pictures of grasp recognition (matplotlib, headless): per-session scores,
and one session over time.

The timeline shows what the numbers cannot: the prompt (label), the muscle (8-channel mean |x|),
the detector's P(contraction) and decision, and which scored windows it got wrong, so a late
reaction to the prompt or an anticipated one is seen at a glance.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import NullFormatter, ScalarFormatter  # noqa: E402

from common.myo_readings import Segment  # noqa: E402
from services.emg import GraspModel, window_ends, window_features  # noqa: E402
from teleop.emg.bench import BenchResult, decisions  # noqa: E402
from teleop.emg.scoring import FIST, REST, Labels, activation, prompt_labels  # noqa: E402

#: The issue's 10th-percentile goals (evaluation participants, aligned scoring), drawn as lines.
P10_GOALS = {"within-session": 0.96, "cross-session": 0.90, "recalibrated": 0.95}


def plot_scores(results: list[BenchResult], path: Path) -> Path:
    """Per protocol, every tested session's balanced accuracy (aligned scoring), sorted, one line
    per detector and split (evaluation solid, development dashed)."""
    protocols = list(dict.fromkeys(r.protocol for r in results))
    fig, axes = plt.subplots(1, len(protocols), figsize=(6.5 * len(protocols), 4.2), squeeze=False)
    for ax, protocol in zip(axes[0], protocols):
        runs = [r for r in results if r.protocol == protocol]
        for r in runs:
            for split, style in (("evaluation", "-"), ("development", "--")):
                scores = sorted(
                    (s.balanced_accuracy, s.session)
                    for s in r.sessions(split)
                    if np.isfinite(s.balanced_accuracy)
                )
                if not scores:
                    continue
                p10 = r.summary(split)["p10_balanced_accuracy"]
                ax.plot(
                    range(1, len(scores) + 1),
                    [b for b, _ in scores],
                    ls=style,
                    marker="o",
                    ms=3,
                    lw=1,
                    label=f"{r.config}, {split}: p10 {p10:.3f}",
                )
                if (
                    r is runs[-1] and split == "evaluation"
                ):  # the lowest sessions named once, for the last detector
                    for rank, (ba, session) in enumerate(scores[:5], start=1):
                        ax.annotate(
                            session,
                            (rank, ba),
                            xytext=(6, -3),
                            textcoords="offset points",
                            fontsize=7,
                        )
        if protocol in P10_GOALS:
            ax.axhline(
                P10_GOALS[protocol],
                color="grey",
                ls="--",
                lw=0.8,
                label=f"p10 goal {P10_GOALS[protocol]}",
            )
        ax.set_xlabel("session rank (lowest first)")
        ax.set_ylabel("balanced accuracy")
        ax.set_title(protocol)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_timeline(
    name: str,
    segments: list[Segment],
    model: GraspModel,
    path: Path,
    decision: str | None = None,
    labels: list[Labels] | None = None,
) -> Path:
    """One session's segments over time: prompt, muscle activity, P(contraction), decision, and the
    scored windows decided wrong against ``labels`` (default: the prompts; aligned labels: their
    changes drawn as lines, blocks not scored hatched)."""
    fc = model.features
    fig, axes = plt.subplots(
        2 * len(segments),
        1,
        figsize=(13, 2.6 * len(segments)),
        squeeze=False,
        gridspec_kw={"height_ratios": [1.2, 1] * len(segments)},
    )
    for k, seg in enumerate(segments):
        lab = labels[k] if labels else prompt_labels(seg)
        top, bottom = axes[2 * k][0], axes[2 * k + 1][0]
        rate = seg.sample_rate_hz
        t = np.arange(len(seg)) / rate
        ends = window_ends(len(seg), fc)
        t_dec = ends / rate
        probability = model.probabilities(window_features(seg.emg, fc))
        closed = decisions(model, probability, decision)
        targets = lab.window_targets(fc)
        for ax in (top, bottom):  # the prompt: squeeze shaded
            ax.fill_between(
                t,
                0,
                1,
                where=seg.grip,
                transform=ax.get_xaxis_transform(),
                color="tab:orange",
                alpha=0.15,
                lw=0,
                step="post",
            )
            if labels:
                ax.fill_between(
                    t,
                    0,
                    1,
                    where=~lab.usable,
                    transform=ax.get_xaxis_transform(),
                    facecolor="none",
                    hatch="//",
                    edgecolor="grey",
                    lw=0,
                    step="post",
                )
                for change in np.flatnonzero(lab.grip[1:] != lab.grip[:-1]) + 1:
                    ax.axvline(change / rate, color="tab:green", lw=0.8, ls=":")
        top.semilogy(t, np.maximum(activation(seg.emg, rate), 0.5), lw=0.7, color="tab:blue")
        top.yaxis.set_major_formatter(ScalarFormatter())
        top.yaxis.set_minor_formatter(NullFormatter())
        top.set_ylabel("mean |x| [counts]")
        top.set_title(
            f"{seg.name}: prompt 'squeeze' shaded"
            + (", the muscle's changes dotted, blocks not scored hatched" if labels else ""),
            fontsize=9,
            loc="left",
        )
        bottom.plot(t_dec, probability, lw=0.8, color="tab:purple", label="P(contraction)")
        bottom.step(
            t_dec,
            closed.astype(float) * 0.9 + 0.05,
            where="post",
            lw=1.0,
            color="black",
            label="closed",
        )
        wrong = ((targets == FIST) & ~closed) | ((targets == REST) & closed)
        bottom.plot(
            t_dec[wrong], np.full(wrong.sum(), -0.06), "|", color="red", ms=6, label="scored, wrong"
        )
        bottom.set_ylim(-0.12, 1.05)
        bottom.set_ylabel("P / decision")
        if k == 0:
            bottom.legend(
                loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=7, ncol=3, frameon=False
            )
        for ax in (top, bottom):
            ax.set_xlim(0, t[-1] if len(t) else 1)
            ax.grid(True, alpha=0.3)
    axes[-1][0].set_xlabel("time in segment [s]")
    fig.suptitle(name, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
