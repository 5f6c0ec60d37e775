"""Aggregation of episode records into the paper-shaped tables, JSON, Markdown and plots."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["aggregate", "intervals", "judges", "markdown", "plot", "scene_key", "transitions"]

TASK_LABELS = {
    "pour_beans": "Pouring Beans",
    "remove_pen_cap": "Pen Cap Removal",
    "handover_screwdriver": "Tool Handover",
    "cups_into_bowl": "Tubes Placement",
    "nest_cups": "Cups Nesting",
}
VARIANT_LABELS = {
    "vanilla": "Vanilla",
    "gate_only": "Gate only",
    "gate_recovery": "Gate + recovery",
    "gate_recovery_refinement": "Gate + recovery + refinement*",
    "full_no_hysteresis": "Full, no hysteresis",
    "full": "Full CoFree",
}


def _mean(xs: list[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


#: Bootstrap resamples of the intervals, and their generator's seed.
BOOTSTRAP = 2000
BOOTSTRAP_SEED = 12345


def scene_key(e: dict[str, Any]) -> tuple:
    """The scene an episode ran on: (seed, task, trial); episodes of one scene share it
    across profiles and variants (the cluster of the bootstrap)."""
    return (e.get("seed", 0), e["task"], e["trial"])


def intervals(
    episodes: list[dict[str, Any]], tasks: list[str], profiles: list[str], variants: list[str]
) -> dict[str, dict[str, Any]]:
    """95 % bootstrap intervals clustered by scene (scenes resampled with replacement within
    each task; every profile and variant of a resampled scene goes with it, so the
    comparisons are paired): per variant `avg_cr_ci`, `avg_sr_ci`, and against vanilla
    `sr_diff_ci` and `cr_reduction_ci` (relative)."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    boot: dict[str, dict[str, list[np.ndarray]]] = {v: {"cr": [], "sr": []} for v in variants}
    for t in tasks:
        scenes = sorted({scene_key(e) for e in episodes if e["task"] == t})
        if not scenes:
            continue
        at = {k: i for i, k in enumerate(scenes)}
        pick = rng.integers(0, len(scenes), (BOOTSTRAP, len(scenes)))
        for v in variants:
            c = np.full((len(scenes), len(profiles)), np.nan)
            s_ = np.full_like(c, np.nan)
            for e in episodes:
                if e["variant"] == v and e["task"] == t and e["profile"] in profiles:
                    i, j = at[scene_key(e)], profiles.index(e["profile"])
                    c[i, j], s_[i, j] = float(e["collision"]), float(e["success"])
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                boot[v]["cr"].append(np.nanmean(c[pick], axis=1))  # (B, profiles)
                boot[v]["sr"].append(np.nanmean(s_[pick], axis=1))
    if not any(boot[v]["cr"] for v in variants):
        return {}

    def avg(parts: list[np.ndarray]) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(np.concatenate(parts, axis=1), axis=1)

    def ci(x: np.ndarray) -> list[float]:
        x = x[np.isfinite(x)]
        if x.size == 0:
            return [float("nan"), float("nan")]
        return [float(np.quantile(x, 0.025)), float(np.quantile(x, 0.975))]

    cr = {v: avg(boot[v]["cr"]) for v in variants}
    sr = {v: avg(boot[v]["sr"]) for v in variants}
    out: dict[str, dict[str, Any]] = {}
    for v in variants:
        o: dict[str, Any] = {"avg_cr_ci": ci(cr[v]), "avg_sr_ci": ci(sr[v])}
        if "vanilla" in variants and v != "vanilla":
            o["sr_diff_ci"] = ci(sr[v] - sr["vanilla"])
            with np.errstate(divide="ignore", invalid="ignore"):
                o["cr_reduction_ci"] = ci(1.0 - cr[v] / cr["vanilla"])
        out[v] = o
    return out


def transitions(
    episodes: list[dict[str, Any]], tasks: list[str], variants: list[str]
) -> dict[str, dict[str, dict[str, int]]]:
    """Paired outcome transitions against vanilla, per variant and task: counts of
    ``"<vanilla outcome> -> <variant outcome>"`` over the episodes with the same scene and
    profile (outcomes: success, collision, timeout, failed (finished without success))."""

    def outcome(e: dict[str, Any]) -> str:
        if e["success"]:
            return "success"
        if e["collision"]:
            return "collision"
        return "timeout" if e["end"] == "timeout" else "failed"

    base = {(scene_key(e), e["profile"]): e for e in episodes if e["variant"] == "vanilla"}
    out: dict[str, dict[str, dict[str, int]]] = {}
    for v in variants:
        if v == "vanilla" or not base:
            continue
        per: dict[str, dict[str, int]] = {t: {} for t in tasks}
        for e in episodes:
            if e["variant"] != v or e["task"] not in per:
                continue
            b = base.get((scene_key(e), e["profile"]))
            if b is None:
                continue
            k = f"{outcome(b)} -> {outcome(e)}"
            per[e["task"]][k] = per[e["task"]].get(k, 0) + 1
        per["all"] = {}
        for t in tasks:
            for k, n in per[t].items():
                per["all"][k] = per["all"].get(k, 0) + n
        out[v] = {t: dict(sorted(d.items())) for t, d in per.items()}
    return out


def judges(episodes: list[dict[str, Any]], tasks: list[str], variants: list[str]) -> dict[str, Any]:
    """How often the world's two contact judges disagree (episodes run with ``--judge
    mujoco``, whose records carry `judge_counts`), per variant, per task and over all
    tasks (``"all"``): executed `cycles`; cycles where `both`, only MuJoCo (`mujoco_only`:
    a contact our primitives missed) or only cofree (`cofree_only`: ours is conservative)
    saw contact; `disagree_cycles` (fraction of executed cycles with either); and over
    `episodes`, the fractions with a MuJoCo-only cycle (`mujoco_only_episodes`), with a
    cofree-only cycle (`cofree_only_episodes`), and with either (`disagree_episodes`).
    Empty when no episode has the counts."""
    out: dict[str, Any] = {}
    for v in variants:
        ev = [e for e in episodes if e["variant"] == v and e.get("judge_counts")]
        if not ev:
            continue
        per: dict[str, Any] = {}
        for t in [*tasks, "all"]:
            et = ev if t == "all" else [e for e in ev if e["task"] == t]
            if not et:
                continue
            keys = ("cycles", "both", "mujoco_only", "cofree_only")
            n = {k: sum(e["judge_counts"][k] for e in et) for k in keys}
            mj = [e["judge_counts"]["mujoco_only"] > 0 for e in et]
            cf = [e["judge_counts"]["cofree_only"] > 0 for e in et]
            off = n["mujoco_only"] + n["cofree_only"]
            per[t] = {
                **n,
                "disagree_cycles": off / n["cycles"] if n["cycles"] else None,
                "episodes": len(et),
                "mujoco_only_episodes": float(np.mean(mj)),
                "cofree_only_episodes": float(np.mean(cf)),
                "disagree_episodes": float(np.mean([a or b for a, b in zip(mj, cf)])),
            }
        out[v] = per
    return out


def aggregate(
    episodes: list[dict[str, Any]], tasks: list[str], profiles: list[str], variants: list[str]
) -> dict[str, Any]:
    """Per variant: `avg_cr`, `avg_sr` (mean over the task x profile cells of the per-cell
    rates), `blocked_steps` (blocked control cycles / all control cycles), `recovery_success`
    (episodes with a block that resumed and succeeded / episodes with a block; None without
    blocked episodes or for vanilla), `recovery_resumed` (of those, the share that resumed:
    the return to the safe set the paper's recovery success measures, whatever the task's
    outcome) and `recovery_resumed_no_collision` (resumed and never collided), per-profile
    averages, and per task x profile `cr`, `sr`,
    `trials` and more. Episodes are sorted first, so the result does not depend on the order
    in which workers returned them."""
    eps = sorted(episodes, key=lambda e: (e["task"], e["trial"], e["profile"], e["variant"]))
    out: dict[str, Any] = {}
    for v in variants:
        ev = [e for e in eps if e["variant"] == v]
        cells: dict[str, dict[str, Any]] = {}
        crs, srs = [], []
        for t in tasks:
            cells[t] = {}
            for p in profiles:
                c = [e for e in ev if e["task"] == t and e["profile"] == p]
                if not c:
                    continue
                cr = float(np.mean([e["collision"] for e in c]))
                sr = float(np.mean([e["success"] for e in c]))
                cyc = sum(e["cycles"] for e in c)
                cells[t][p] = {
                    "cr": cr,
                    "sr": sr,
                    "trials": len(c),
                    "task_success": float(np.mean([e["task_success"] for e in c])),
                    "timeouts": float(np.mean([e["end"] == "timeout" for e in c])),
                    "blocked_steps": (sum(e["blocked_cycles"] for e in c) / cyc) if cyc else 0.0,
                }
                crs.append(cr)
                srs.append(sr)
        per_profile = {}
        for p in profiles:
            pc = [cells[t][p] for t in tasks if p in cells[t]]
            if pc:
                per_profile[p] = {
                    "avg_cr": _mean([x["cr"] for x in pc]),
                    "avg_sr": _mean([x["sr"] for x in pc]),
                }
        per_task = {}
        for t in tasks:
            tc = list(cells[t].values())
            if tc:
                et = [e for e in ev if e["task"] == t]
                cyc_t = sum(e["cycles"] for e in et)
                per_task[t] = {
                    "avg_cr": _mean([x["cr"] for x in tc]),
                    "avg_sr": _mean([x["sr"] for x in tc]),
                    "timeouts": _mean([float(e["end"] == "timeout") for e in et]),
                    "blocked_steps": (sum(e["blocked_cycles"] for e in et) / cyc_t) if cyc_t else 0.0,
                    "blocked_s_per_episode": _mean([e["blocked_cycles"] / 30.0 for e in et]),
                }
        cycles = sum(e["cycles"] for e in ev)
        blocked_eps = [e for e in ev if e["blocks"] > 0]
        gated = v != "vanilla"
        reasons: dict[str, int] = {}
        for e in ev:
            for k, n in e["reasons"].items():
                reasons[k] = reasons.get(k, 0) + n
        out[v] = {
            "avg_cr": _mean(crs),
            "avg_sr": _mean(srs),
            "blocked_steps": (sum(e["blocked_cycles"] for e in ev) / cycles) if (cycles and gated) else None,
            "recovery_success": (
                float(np.mean([e["recovered"] for e in blocked_eps])) if (blocked_eps and gated) else None
            ),
            "recovery_resumed": (
                float(np.mean([e["resumes"] > 0 for e in blocked_eps])) if (blocked_eps and gated) else None
            ),
            "recovery_resumed_no_collision": (
                float(np.mean([e["resumes"] > 0 and not e["collision"] for e in blocked_eps]))
                if (blocked_eps and gated)
                else None
            ),
            "blocked_episodes": len(blocked_eps),
            "episodes": len(ev),
            "cycles": cycles,
            "timeouts": float(np.mean([e["end"] == "timeout" for e in ev])) if ev else None,
            "reasons": dict(sorted(reasons.items())),
            "per_profile": per_profile,
            "per_task": per_task,
            "tasks": cells,
        }
    for v, o in intervals(eps, tasks, profiles, variants).items():
        out[v].update(o)
    for v, o in transitions(eps, tasks, variants).items():
        out[v]["transitions"] = o
    for v, o in judges(eps, tasks, variants).items():
        out[v]["judge"] = o
    return out


def _f(x: float | None) -> str:
    return "--" if x is None else f"{x:.2f}"


def _ci(x: list[float] | None, pct: bool = False) -> str:
    if not x:
        return "--"
    if pct:
        return f"[{100 * x[0]:.1f} %, {100 * x[1]:.1f} %]"
    return f"[{x[0]:.3f}, {x[1]:.3f}]"


def _interval_lines(res: dict[str, Any], tasks: list[str], variants: list[str]) -> list[str]:
    """The intervals, the per-task outcome table and the paired transitions (Markdown)."""
    lines = [
        "95 % bootstrap intervals (scenes resampled within each task, paired across variants):",
        "",
        "| Variant | Avg CR | 95 % CI | Avg SR | 95 % CI | SR - vanilla | CR reduction |",
        "|---|---|---|---|---|---|---|",
    ]
    for v in variants:
        r = res[v]
        lines.append(
            f"| {VARIANT_LABELS[v]} | {_f(r['avg_cr'])} | {_ci(r.get('avg_cr_ci'))} | {_f(r['avg_sr'])} | "
            f"{_ci(r.get('avg_sr_ci'))} | {_ci(r.get('sr_diff_ci'))} | {_ci(r.get('cr_reduction_ci'), True)} |"
        )
    lines += ["", "Per task (all profiles): CR / SR / timeouts / blocked s per episode", ""]
    lines.append("| Task | " + " | ".join(VARIANT_LABELS[v] for v in variants) + " |")
    lines.append("|---|" + "---|" * len(variants))
    for t in tasks:
        row = [TASK_LABELS.get(t, t)]
        for v in variants:
            pt = res[v]["per_task"].get(t)
            row.append(
                "--"
                if pt is None
                else f"{_f(pt['avg_cr'])} / {_f(pt['avg_sr'])} / {_f(pt['timeouts'])} / "
                f"{pt['blocked_s_per_episode']:.1f}"
            )
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    for v in variants:
        tr = res[v].get("transitions")
        if not tr:
            continue
        lines.append(f"Paired outcomes, vanilla -> {VARIANT_LABELS[v]} (episodes):")
        lines.append("")
        keys = sorted({k for d in tr.values() for k in d})
        lines.append("| Task | " + " | ".join(keys) + " |")
        lines.append("|---|" + "---|" * len(keys))
        for t in [*tasks, "all"]:
            d = tr.get(t, {})
            lines.append(f"| {TASK_LABELS.get(t, t)} | " + " | ".join(str(d.get(k, 0)) for k in keys) + " |")
        lines.append("")
    return lines


def _judge_lines(res: dict[str, Any], tasks: list[str], variants: list[str]) -> list[str]:
    """The contact judges' disagreement table (Markdown; none without `judge` sections)."""
    if not any("judge" in res[v] for v in variants):
        return []
    lines = [
        "## Contact judges: MuJoCo (vendor meshes) vs. our primitives",
        "",
        (
            "The world's ground truth is MuJoCo's verdict; ours is computed alongside. Cycles: "
            "executed control cycles where both / only MuJoCo (our primitives missed a contact) / "
            "only cofree (ours is conservative) saw contact; disagreement as a fraction of the "
            "executed cycles and of the episodes (an episode ends at MuJoCo's first contact)."
        ),
        "",
        (
            "| Variant | Task | cycles | both | MuJoCo only | cofree only | disagree (cycles) "
            "| episodes | MuJoCo-only episodes | cofree-only episodes | disagree (episodes) |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in variants:
        for t in [*tasks, "all"]:
            j = res[v].get("judge", {}).get(t)
            if j is None:
                continue
            dc = "--" if j["disagree_cycles"] is None else f"{100 * j['disagree_cycles']:.2f} %"
            lines.append(
                f"| {VARIANT_LABELS[v]} | {TASK_LABELS.get(t, t)} | {j['cycles']} | {j['both']} | "
                f"{j['mujoco_only']} | {j['cofree_only']} | {dc} | {j['episodes']} | "
                f"{100 * j['mujoco_only_episodes']:.1f} % | {100 * j['cofree_only_episodes']:.1f} % | "
                f"{100 * j['disagree_episodes']:.1f} % |"
            )
    lines.append("")
    return lines


def markdown(
    res: dict[str, Any], tasks: list[str], profiles: list[str], variants: list[str], meta: dict[str, Any]
) -> str:
    """Table 1 (CR / SR per task and average, per profile, vanilla vs. full), the ablation
    table, and the per-profile ablation."""
    lines = ["# Closed-loop simulation benchmark: results", ""]
    lines.append(
        f"{meta['trials']} trials per task x profile x variant, {meta['episodes']} episodes, "
        f"seed {meta['seed']}, {meta['workers']} workers, {meta['wall_s']:.0f} s wall. "
        f"Estimator: `{meta['model']}`; pipeline config: `{meta['pipeline_config']}`; "
        f"pipeline objects: {meta['pipeline_objects']} (scale {meta['object_scale']})."
    )
    lines.append("")
    pair = [v for v in ("vanilla", "full") if v in variants]
    if pair:
        lines.append("## Table 1: collision rate (CR, lower is better) and success rate (SR) per task")
        lines.append("")
        head = (
            "| Profile | Variant | "
            + " | ".join(f"{TASK_LABELS.get(t, t)} CR | SR" for t in tasks)
            + " | **Avg CR** | **Avg SR** |"
        )
        lines.append(head)
        lines.append("|" + "---|" * (2 + 2 * len(tasks) + 2))
        for p in profiles:
            for v in pair:
                cells = res[v]["tasks"]
                row = [p, VARIANT_LABELS[v]]
                for t in tasks:
                    c = cells[t].get(p)
                    row += [_f(c["cr"] if c else None), _f(c["sr"] if c else None)]
                pp = res[v]["per_profile"].get(p, {})
                row += [f"**{_f(pp.get('avg_cr'))}**", f"**{_f(pp.get('avg_sr'))}**"]
                lines.append("| " + " | ".join(row) + " |")
        lines.append("")
        if len(pair) == 2:
            a, b = res["vanilla"], res["full"]
            if a["avg_cr"] is not None and b["avg_cr"] is not None:
                rel = (a["avg_cr"] - b["avg_cr"]) / a["avg_cr"] if a["avg_cr"] > 0 else 0.0
                lines.append(
                    f"Average over profiles and tasks: CR {a['avg_cr']:.3f} -> {b['avg_cr']:.3f} "
                    f"({100 * rel:+.1f} % relative reduction; target >= 57.6 %), SR {a['avg_sr']:.3f} -> "
                    f"{b['avg_sr']:.3f} ({b['avg_sr'] - a['avg_sr']:+.3f}; target >= +0.16)."
                )
                lines.append("")
                if "avg_cr_ci" in b:
                    lines += _interval_lines(res, tasks, variants)
    lines.append("## Ablation (averaged over all profiles and tasks)")
    lines.append("")
    lines.append(
        "| Variant | Avg. CR | Avg. SR | Blocked steps | Recovery success | resumed (no collision) |"
        " blocked episodes | timeouts |"
    )
    lines.append("|---|---|---|---|---|---|---|---|")
    for v in variants:
        r = res[v]
        lines.append(
            f"| {VARIANT_LABELS[v]} | {_f(r['avg_cr'])} | {_f(r['avg_sr'])} | {_f(r['blocked_steps'])} | "
            f"{_f(r['recovery_success'])} | {_f(r.get('recovery_resumed'))} "
            f"({_f(r.get('recovery_resumed_no_collision'))}) | "
            f"{r['blocked_episodes']}/{r['episodes']} | {_f(r['timeouts'])} |"
        )
    lines.append("")
    lines.append("\\* without the auxiliary clearance / time-to-contact heads.")
    lines.append("")
    lines.append("## Average CR / SR per profile and variant")
    lines.append("")
    lines.append("| Profile | " + " | ".join(VARIANT_LABELS[v] for v in variants) + " |")
    lines.append("|---|" + "---|" * len(variants))
    for p in profiles:
        row = [p]
        for v in variants:
            pp = res[v]["per_profile"].get(p, {})
            row.append(f"{_f(pp.get('avg_cr'))} / {_f(pp.get('avg_sr'))}")
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    lines += _judge_lines(res, tasks, variants)
    lines.append("## Gate decisions (control cycles by reason)")
    lines.append("")
    for v in variants:
        top = sorted(res[v]["reasons"].items(), key=lambda kv: -kv[1])
        lines.append(f"- {VARIANT_LABELS[v]}: " + ", ".join(f"{k} {n}" for k, n in top))
    lines.append("")
    return "\n".join(lines)


def plot(
    res: dict[str, Any], tasks: list[str], profiles: list[str], variants: list[str], out: Path
) -> list[str]:
    """Bar charts like the paper's figure: CR and SR per task (vanilla vs. full, averaged
    over profiles), per profile, and the ablation. Returns the file names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        files.append(name)

    pair = [v for v in ("vanilla", "full") if v in variants]
    if pair:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        for ax, metric in zip(axes, ("cr", "sr")):
            x = np.arange(len(tasks))
            wdt = 0.8 / len(pair)
            for i, v in enumerate(pair):
                vals = [
                    np.mean(
                        [res[v]["tasks"][t][p][metric] for p in profiles if p in res[v]["tasks"][t]]
                        or [np.nan]
                    )
                    for t in tasks
                ]
                errs = [
                    np.std(
                        [res[v]["tasks"][t][p][metric] for p in profiles if p in res[v]["tasks"][t]]
                        or [np.nan]
                    )
                    for t in tasks
                ]
                ax.bar(
                    x + (i - (len(pair) - 1) / 2) * wdt,
                    vals,
                    wdt,
                    yerr=errs,
                    capsize=3,
                    label=VARIANT_LABELS[v],
                )
            ax.set_xticks(x, [TASK_LABELS.get(t, t) for t in tasks], rotation=20)
            ax.set_ylim(0, 1)
            ax.set_ylabel("collision rate" if metric == "cr" else "success rate")
            ax.set_title(("CR" if metric == "cr" else "SR") + " per task (mean +- sd over profiles)")
            ax.legend()
        save(fig, "closed_loop_tasks.png")
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        for ax, metric in zip(axes, ("avg_cr", "avg_sr")):
            x = np.arange(len(profiles))
            wdt = 0.8 / len(pair)
            for i, v in enumerate(pair):
                vals = [res[v]["per_profile"].get(p, {}).get(metric, np.nan) for p in profiles]
                ax.bar(x + (i - (len(pair) - 1) / 2) * wdt, vals, wdt, label=VARIANT_LABELS[v])
            ax.set_xticks(x, profiles, rotation=20)
            ax.set_ylim(0, 1)
            ax.set_title(("Avg. CR" if metric == "avg_cr" else "Avg. SR") + " per profile")
            ax.legend()
        save(fig, "closed_loop_profiles.png")
    fig, ax = plt.subplots(figsize=(10, 4))
    metrics = [
        ("avg_cr", "Avg. CR"),
        ("avg_sr", "Avg. SR"),
        ("blocked_steps", "Blocked steps"),
        ("recovery_success", "Recovery success"),
    ]
    x = np.arange(len(variants))
    wdt = 0.8 / len(metrics)
    for i, (m, label) in enumerate(metrics):
        vals = [res[v][m] if res[v][m] is not None else np.nan for v in variants]
        ax.bar(x + (i - (len(metrics) - 1) / 2) * wdt, vals, wdt, label=label)
    ax.set_xticks(x, [VARIANT_LABELS[v] for v in variants], rotation=15)
    ax.set_ylim(0, 1)
    ax.set_title("Ablation (all profiles and tasks)")
    ax.legend(ncol=4, fontsize=8)
    save(fig, "closed_loop_ablation.png")
    return files
