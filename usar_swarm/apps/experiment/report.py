"""Experiment report: our exploration times beside the reference's, per cell, with pictures.

Pure of process logic: it takes result rows (as ``results.read_results`` gives them), the
trial list, coverage curves and session wall times, and writes ``report.md``,
``figure21.png`` (exploration time against team size per world size, the seed thesis'
Figure 21, ours solid and the reference dashed) and ``coverage_curves.png``. A cell's time is
the mean over its starts of the trials that reached the target; a cell with a trial that did
not reach it is flagged, since a mean over the successes alone flatters it.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from usar_swarm.apps.experiment.trials import Trial
from usar_swarm.base import atomic

# Coverage levels the report gives the team's time to besides the target: the bulk of the
# exploration (where the radio decides how the robots split the work) apart from its tail
# (the last few rooms or corners, where one seed can decide a cell's mean)
MILESTONES = (0.5, 0.8, 0.9)


@dataclass(frozen=True)
class Cell:
    """One (profile, world, team size) cell of the table."""

    profile: str
    world: str
    robots: int
    expected: int  # trials in the matrix
    run: int  # trials with a result
    reached: int  # trials that reached the coverage target
    mean_time_s: float | None  # mean exploration time of the trials that reached it
    reference_s: float | None
    distance_m: float | None = None  # mean team distance driven, over the trials run
    goals_per_robot: float | None = None  # mean explorer goals per robot
    explored_twice: float | None = None  # mean share of the explored area mapped twice
    # Per level of MILESTONES: mean time to reach it over the trials whose curve did, and how
    # many of the cell's curves did (of ``curves``)
    milestones_s: tuple[float | None, ...] = (None,) * len(MILESTONES)
    milestones_reached: tuple[int, ...] = (0,) * len(MILESTONES)
    curves: int = 0

    @property
    def complete(self) -> bool:
        return self.expected > 0 and self.reached == self.expected

    @property
    def below_reference(self) -> bool | None:
        if self.mean_time_s is None or self.reference_s is None or not self.complete:
            return None
        return self.mean_time_s < self.reference_s


def time_to(curve: np.ndarray, level: float) -> float | None:
    """First sim time at which a (t, coverage) curve reaches ``level``; None if it never does."""
    if len(curve) == 0:
        return None
    hit = np.flatnonzero(curve[:, 1] >= level)
    return float(curve[hit[0], 0]) if len(hit) else None


def cells(
    trials: Sequence[Trial],
    rows: Sequence[Mapping[str, Any]],
    *,
    reference: Mapping[str, Mapping[int, float]],
    curves: Mapping[Trial, np.ndarray] | None = None,
) -> list[Cell]:
    """The table's cells, in the matrix's order, from the trials and their result rows (and
    coverage curves, for the milestones)."""
    curves = curves or {}
    by_id = {r["trial_id"]: r for r in rows}
    order: dict[tuple[str, str, int], list[Trial]] = {}
    for t in trials:
        order.setdefault(t.cell, []).append(t)
    out = []
    for (profile, world, robots), members in order.items():
        got = [by_id[t.id] for t in members if t.id in by_id]
        times = [float(r["exploration_time_s"]) for r in got if r["reached"]]

        def mean_of(key: str, got: list[Mapping[str, Any]] = got) -> float | None:
            values = [float(r[key]) for r in got if r.get(key) not in (None, "")]
            return float(np.mean(values)) if values else None

        mine = [curves[t] for t in members if t.id in by_id and t in curves]
        hits = [
            [v for v in (time_to(c, level) for c in mine) if v is not None] for level in MILESTONES
        ]

        out.append(
            Cell(
                profile=profile,
                world=world,
                robots=robots,
                expected=len(members),
                run=len(got),
                reached=len(times),
                mean_time_s=float(np.mean(times)) if times else None,
                reference_s=reference.get(world, {}).get(robots),
                distance_m=mean_of("distance_m"),
                goals_per_robot=mean_of("goals_per_robot"),
                explored_twice=mean_of("explored_twice"),
                milestones_s=tuple(float(np.mean(h)) if h else None for h in hits),
                milestones_reached=tuple(len(h) for h in hits),
                curves=len(mine),
            )
        )
    return out


def world_name(world: str) -> str:
    """``20x20`` for a size label, the label itself for a named world (``building``)."""
    return f"{world}x{world}" if world.replace(".", "", 1).isdigit() else world


def falls_with_team_size(row: Sequence[Cell]) -> bool | None:
    """Whether a row's time at the largest team is below that at the smallest (the seed's own
    20 m row rises from 5 to 6 robots, so step-by-step monotony is not asked); None while a
    cell of the row is missing."""
    ordered = sorted(row, key=lambda c: c.robots)
    if len(ordered) < 2 or any(c.mean_time_s is None for c in ordered):
        return None
    return ordered[-1].mean_time_s < ordered[0].mean_time_s  # type: ignore[operator]


@dataclass(frozen=True)
class Pair:
    """The same (world, team size) cell in two tables: ours and the one compared with."""

    world: str
    robots: int
    ours: Cell
    theirs: Cell

    @property
    def ratio(self) -> float | None:
        """Our mean time over theirs, when both cells are complete (a mean over the successes
        alone would flatter the cell with failures)."""
        a, b = self.ours, self.theirs
        if not (a.complete and b.complete) or not a.mean_time_s or not b.mean_time_s:
            return None
        return a.mean_time_s / b.mean_time_s


@dataclass(frozen=True)
class Comparison:
    """Two tables side by side: a profile against another of the same experiment, or this
    experiment against a baseline experiment (the comm-loss matrix against the plain one)."""

    title: str
    note: str
    pairs: list[Pair]

    def ratios(self) -> list[float]:
        return [r for r in (p.ratio for p in self.pairs) if r is not None]


def pair_cells(ours: Sequence[Cell], theirs: Sequence[Cell]) -> list[Pair]:
    """Cells of ``ours`` with their counterpart (same world and team size) in ``theirs``."""
    index = {(c.world, c.robots): c for c in theirs}
    return [
        Pair(c.world, c.robots, c, index[(c.world, c.robots)])
        for c in ours
        if (c.world, c.robots) in index
    ]


def profile_comparisons(table: Sequence[Cell]) -> list[Comparison]:
    """Every later profile against the first one, on the rows both ran: the training profile
    against the full one, whose exploration times it should match within 15 %."""
    profiles = list(dict.fromkeys(c.profile for c in table))
    out = []
    for first, other in ((profiles[0], p) for p in profiles[1:]):
        mine = [c for c in table if c.profile == first]
        theirs = [c for c in table if c.profile == other]
        pairs = pair_cells(mine, theirs)
        if pairs:
            out.append(
                Comparison(
                    f"Profile `{first}` against profile `{other}`",
                    f"*{first} / {other}* per cell, then the ratio.",
                    pairs,
                )
            )
    return out


def baseline_comparisons(
    table: Sequence[Cell], baseline: Sequence[Cell], *, name: str
) -> list[Comparison]:
    """This experiment against a baseline experiment, profile by profile."""
    out = []
    for profile in dict.fromkeys(c.profile for c in table):
        pairs = pair_cells(
            [c for c in table if c.profile == profile],
            [c for c in baseline if c.profile == profile],
        )
        if pairs:
            out.append(
                Comparison(
                    f"Against `{name}`, profile `{profile}`",
                    f"*this experiment / {name}* per cell, then the ratio (above 1: slower).",
                    pairs,
                )
            )
    return out


def _render_comparison(comp: Comparison, teams: Sequence[int]) -> list[str]:
    lines = [f"## {comp.title}", "", comp.note, ""]
    lines.append("| world | " + " | ".join(f"{n} robots" for n in teams) + " | mean ratio |")
    lines.append("|---" * (len(teams) + 2) + "|")
    for world in dict.fromkeys(p.world for p in comp.pairs):
        by_n = {p.robots: p for p in comp.pairs if p.world == world}
        parts, ratios = [], []
        for n in teams:
            p = by_n.get(n)
            if p is None:
                parts.append("")
                continue
            r = p.ratio
            if r is not None:
                ratios.append(r)
            parts.append(
                f"{_fmt(p.ours.mean_time_s)} / {_fmt(p.theirs.mean_time_s)} "
                + ("(-)" if r is None else f"({r:.2f}x)")
            )
        mean = f"{np.mean(ratios):.2f}x" if ratios else "-"
        lines.append(f"| {world_name(world)} | " + " | ".join(parts) + f" | {mean} |")
    ratios = comp.ratios()
    if ratios:
        within = sum(1 for r in ratios if abs(r - 1.0) <= 0.15)
        lines += [
            "",
            f"- complete cell pairs: {len(ratios)}; mean ratio {np.mean(ratios):.2f}x "
            f"(min {min(ratios):.2f}x, max {max(ratios):.2f}x); within 15 %: "
            f"{within} of {len(ratios)}",
        ]
    lines.append("")
    return lines


def _render_team_figures(table: Sequence[Cell]) -> list[str]:
    """Per cell what the team did besides the time, when the results have it."""
    if all(c.distance_m is None and c.goals_per_robot is None for c in table):
        return []
    several = len({c.profile for c in table}) > 1
    first = {(c.world, c.robots): c for c in reversed(table)}  # the first table's cells
    lines = [
        "## Team figures",
        "",
        "Per cell, means over its trials: exploration time (s, of the trials that reached the "
        "target), distance driven by the whole team (m), goals the explorer chose per robot, "
        "share of the explored area that two or more robots mapped themselves"
        + (
            f", and the time over the first table's (`{table[0].profile}`) in the same world "
            "and team size."
            if several
            else "."
        ),
        "",
        "| table | world | robots | time s | distance m | goals / robot | explored twice |"
        + (" time / first |" if several else ""),
        "|---" * (8 if several else 7) + "|",
    ]
    for c in table:
        ref = first.get((c.world, c.robots))
        pair = Pair(c.world, c.robots, c, ref) if ref is not None else None
        ratio = pair.ratio if pair is not None else None
        twice = "-" if c.explored_twice is None else f"{c.explored_twice:.1%}"
        goals = "-" if c.goals_per_robot is None else f"{c.goals_per_robot:.1f}"
        lines.append(
            f"| `{c.profile}` | {world_name(c.world)} | {c.robots} | {_fmt(c.mean_time_s)}"
            f"{'' if c.complete else ' !'} | {_fmt(c.distance_m)} | {goals} | {twice} |"
            + ((" - |" if ratio is None else f" {ratio:.2f}x |") if several else "")
        )
    lines.append("")
    return lines


def _render_milestones(table: Sequence[Cell], coverage_target: float) -> list[str]:
    """Per cell the mean time to each coverage milestone and to the target; with several
    tables, each over the first table's in the same world and team size."""
    if not any(c.curves for c in table):
        return []
    levels = [m for m in MILESTONES if m < coverage_target]
    several = len({c.profile for c in table}) > 1
    first = {(c.world, c.robots): c for c in reversed(table)}
    lines = [
        "## Coverage milestones",
        "",
        "Per cell, the mean sim time (s) to each coverage level, from the trials' coverage "
        "curves, and to the target. A level some of the cell's trials did not reach is marked "
        "`!` (the mean is over those that did)"
        + (
            f". In brackets: over the first table's (`{table[0].profile}`) in the same world "
            "and team size."
            if several
            else "."
        ),
        "",
        "| table | world | robots | "
        + " | ".join(f"{m:.0%}" for m in levels)
        + f" | {coverage_target:.0%} |",
        "|---" * (4 + len(levels)) + "|",
    ]
    for c in table:
        ref = first.get((c.world, c.robots))
        parts = [
            _with_ratio(value, ref.milestones_s[i] if ref else None, several, reached < c.curves)
            for i, (level, value, reached) in enumerate(
                zip(MILESTONES, c.milestones_s, c.milestones_reached, strict=True)
            )
            if level < coverage_target
        ]
        parts.append(
            _with_ratio(c.mean_time_s, ref.mean_time_s if ref else None, several, not c.complete)
        )
        lines.append(
            f"| `{c.profile}` | {world_name(c.world)} | {c.robots} | " + " | ".join(parts) + " |"
        )
    lines.append("")
    return lines


def _with_ratio(value: float | None, ref: float | None, ratio: bool, short: bool) -> str:
    text = _fmt(value) + (" !" if short and value is not None else "")
    if ratio and value is not None and ref:
        text += f" ({value / ref:.2f}x)"
    return text


def _rows_of(table: Sequence[Cell]) -> dict[tuple[str, str], list[Cell]]:
    rows: dict[tuple[str, str], list[Cell]] = {}
    for c in table:
        rows.setdefault((c.profile, c.world), []).append(c)
    return rows


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def render_markdown(
    table: Sequence[Cell],
    *,
    title: str,
    source: str = "",
    matrix_wall_s: float | None = None,
    serial_wall_s: float | None = None,
    coverage_target: float = 0.95,
    comparisons: Sequence[Comparison] = (),
    code: str = "",
) -> str:
    """The report's text: one table per profile (ours / reference, per cell), completion,
    the checks of the issue, the comparisons (profile against profile, against a baseline
    experiment), the matrix's wall time."""
    teams = sorted({c.robots for c in table})
    rows = _rows_of(table)
    lines = [f"# {title}", ""]
    if source:
        lines += [f"Reference: {source}", ""]
    lines += [
        f"Exploration time to {coverage_target:.0%} coverage, simulated seconds, mean over the "
        "starts; each cell is *ours / reference = their ratio*, then trials that reached the "
        "target out of "
        "the trials of the cell. A cell with a missing or failed trial is marked `!`.",
        "",
    ]
    for profile in dict.fromkeys(c.profile for c in table):
        lines += [f"## Profile `{profile}`", ""]
        lines.append("| world | " + " | ".join(f"{n} robots" for n in teams) + " | falls |")
        lines.append("|---" * (len(teams) + 2) + "|")
        for (p, world), row in rows.items():
            if p != profile:
                continue
            by_n = {c.robots: c for c in row}
            parts = []
            for n in teams:
                c = by_n.get(n)
                if c is None:
                    parts.append("")
                    continue
                mark = "" if c.complete else " !"
                ratio = (
                    f" = {c.mean_time_s / c.reference_s:.2f}x"
                    if c.mean_time_s is not None and c.reference_s
                    else ""
                )
                parts.append(
                    f"{_fmt(c.mean_time_s)} / {_fmt(c.reference_s)}{ratio} "
                    f"({c.reached}/{c.expected}){mark}"
                )
            falls = {True: "yes", False: "no", None: "-"}[falls_with_team_size(row)]
            lines.append(f"| {world_name(world)} | " + " | ".join(parts) + f" | {falls} |")
        lines.append("")
    for comp in comparisons:
        lines += _render_comparison(comp, teams)
    lines += _render_team_figures(table)
    lines += _render_milestones(table, coverage_target)

    expected = sum(c.expected for c in table)
    reached = sum(c.reached for c in table)
    ran = sum(c.run for c in table)
    compared = [c for c in table if c.reference_s is not None]
    below = [c for c in compared if c.below_reference]
    row_checks = [falls_with_team_size(r) for r in rows.values()]
    lines += [
        "## Summary",
        "",
        f"- trials: {ran} of {expected} run; {reached} reached {coverage_target:.0%} "
        f"(completion rate {reached / expected:.1%} of the matrix"
        + (f", {reached / ran:.1%} of the trials run)" if ran else ")"),
    ]
    for profile in dict.fromkeys(c.profile for c in table):
        mine = [c for c in table if c.profile == profile]
        n_exp, n_reached = sum(c.expected for c in mine), sum(c.reached for c in mine)
        lines.append(
            f"  - profile `{profile}`: {n_reached} of {n_exp} reached the target "
            f"({sum(c.run for c in mine)} run)"
        )
    lines += [
        f"- cells below the reference, every trial reaching the target: {len(below)} of "
        f"{len(compared)}",
        f"- rows whose time falls from the smallest to the largest team: "
        f"{sum(1 for v in row_checks if v)} of {len(row_checks)}",
    ]
    if matrix_wall_s is not None:
        lines.append(
            f"- wall time of the matrix on this machine: {matrix_wall_s:.0f} s "
            f"({matrix_wall_s / 3600:.2f} h)"
            + (
                f"; trials one after another would take {serial_wall_s:.0f} s"
                if serial_wall_s
                else ""
            )
        )
    if code:
        lines.append(f"- code the trials ran on: {code}")
    lines += ["", "![Figure 21](figure21.png)", "", "![coverage curves](coverage_curves.png)", ""]
    return "\n".join(lines)


def code_summary(sessions: Sequence[Mapping[str, Any]], ids: set[str]) -> str:
    """Which commits ran the matrix's trials, and how many each. A trial run again by a later
    session (its folder removed to redo it) counts for the last session that names it."""
    last: dict[str, str] = {}
    for s in sessions:
        code = s.get("code") or "unknown (not a git checkout)"
        for i in s.get("trial_ids", []):
            if i in ids:
                last[i] = code
    counts: dict[str, int] = {}
    for code in last.values():
        counts[code] = counts.get(code, 0) + 1
    return ", ".join(
        f"`{code[:12]}{'-dirty' if code.endswith('-dirty') else ''}` ({n} trials)"
        for code, n in counts.items()
    )


def plot_figure21(
    table: Sequence[Cell],
    path: Path,
    *,
    reference: Mapping[str, Mapping[int, float]],
    baseline: Sequence[Cell] = (),
    baseline_name: str = "baseline",
) -> None:
    """Exploration time against team size, one line per world size (ours solid with markers,
    the reference dashed in the same colour, a baseline experiment dotted), one panel per
    profile."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    profiles = list(dict.fromkeys(c.profile for c in table))
    worlds = list(dict.fromkeys(c.world for c in table))
    colours = {w: plt.get_cmap("tab10")(i % 10) for i, w in enumerate(worlds)}
    fig, axes = plt.subplots(1, len(profiles), figsize=(6 * len(profiles), 4.5), squeeze=False)
    for ax, profile in zip(axes[0], profiles, strict=True):
        for world in worlds:
            row = sorted(
                (c for c in table if c.profile == profile and c.world == world),
                key=lambda c: c.robots,
            )
            if not row:
                continue
            n = [c.robots for c in row]
            ours = [c.mean_time_s if c.mean_time_s is not None else math.nan for c in row]
            ax.plot(n, ours, "-o", color=colours[world], label=f"{world_name(world)} ours")
            base = sorted(
                (
                    c
                    for c in baseline
                    if c.profile == profile and c.world == world and c.mean_time_s is not None
                ),
                key=lambda c: c.robots,
            )
            if base:
                ax.plot(
                    [c.robots for c in base],
                    [c.mean_time_s for c in base],
                    ":x",
                    color=colours[world],
                    alpha=0.8,
                    label=f"{world_name(world)} {baseline_name}",
                )
            ref = reference.get(world, {})
            if ref:
                rn = sorted(ref)
                ax.plot(
                    rn,
                    [ref[k] for k in rn],
                    "--",
                    color=colours[world],
                    alpha=0.7,
                    label=f"{world_name(world)} seed",
                )
        ax.set_xticks(sorted({c.robots for c in table}))
        ax.set_title(f"profile {profile}")
        ax.set_xlabel("team size (robots)")
        ax.set_ylabel("exploration time (sim s, log scale)")
        if any(y > 0 for line in ax.get_lines() for y in line.get_ydata() if y == y):
            ax.set_yscale("log")  # ours and the seed's differ by an order of magnitude
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    with atomic.replacing(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def plot_tables(table: Sequence[Cell], path: Path) -> None:
    """Exploration time per (world, team size), one bar per table (profile and variant), each
    over the first table's time in the same cell written above it: what a radio model costs
    against the connected one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(c.profile for c in table))
    groups = list(dict.fromkeys((c.world, c.robots) for c in table))
    by = {(c.profile, c.world, c.robots): c for c in table}
    width = 0.8 / max(1, len(labels))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(groups) * len(labels) / 2), 4.5))
    for i, label in enumerate(labels):
        xs, ys = [], []
        for g, (world, robots) in enumerate(groups):
            c = by.get((label, world, robots))
            if c is None or c.mean_time_s is None:
                continue
            xs.append(g + (i - (len(labels) - 1) / 2) * width)
            ys.append(c.mean_time_s)
            first = by.get((labels[0], world, robots))
            if first is not None and first.mean_time_s:
                ax.text(xs[-1], ys[-1], f"{ys[-1] / first.mean_time_s:.2f}", ha="center",
                        va="bottom", fontsize=7)  # fmt: skip
        ax.bar(xs, ys, width=width, label=label, color=f"C{i % 10}")
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([f"{world_name(w)}, {n} robots" for w, n in groups], fontsize=8)
    ax.set_ylabel("exploration time (sim s)")
    ax.set_title(f"exploration time; numbers: over {labels[0]}")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic.replacing(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def plot_coverage_curves(
    curves: Mapping[Trial, np.ndarray], path: Path, *, target: float = 0.95
) -> None:
    """Coverage against sim time for every trial, one panel per (profile, world), coloured by
    team size; the target as a dotted line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = list(dict.fromkeys((t.label, t.world) for t in curves))
    teams = sorted({t.robots for t in curves})
    cmap = plt.get_cmap("viridis")
    colour = {n: cmap(i / max(1, len(teams) - 1)) for i, n in enumerate(teams)}
    cols = min(3, max(1, len(panels)))
    nrows = max(1, math.ceil(len(panels) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(5 * cols, 3.6 * nrows), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (profile, world) in zip(axes.flat, panels, strict=False):
        seen: set[int] = set()
        for trial, curve in curves.items():
            if (trial.label, trial.world) != (profile, world) or len(curve) == 0:
                continue
            label = f"{trial.robots} robots" if trial.robots not in seen else None
            seen.add(trial.robots)
            ax.plot(curve[:, 0], curve[:, 1], color=colour[trial.robots], lw=1, label=label)
        ax.axhline(target, color="k", ls=":", lw=0.8)
        ax.set_title(f"{world_name(world)}, profile {profile}", fontsize=9)
        ax.set_xlabel("sim time (s)")
        ax.set_ylabel("coverage")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic.replacing(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def matrix_wall_s(sessions: Sequence[Mapping[str, Any]]) -> float | None:
    """Wall time of the matrix: the time covered by the sessions that ran trials (a resumed
    experiment is the sum of its parts; sessions that ran side by side count once)."""
    spans = []
    for s in sessions:
        if not s.get("trials_run"):
            continue
        try:
            start = dt.datetime.fromisoformat(str(s["started"])).timestamp()
        except (KeyError, ValueError):
            start = None
        spans.append((start, float(s["wall_s"])))
    if not spans:
        return None
    total = sum(w for t, w in spans if t is None)
    end = -math.inf
    for t, w in sorted((t, w) for t, w in spans if t is not None):
        total += max(0.0, t + w - max(t, end))
        end = max(end, t + w)
    return total


def write_report(
    out_dir: Path,
    *,
    title: str,
    trials: Sequence[Trial],
    rows: Sequence[Mapping[str, Any]],
    curves: Mapping[Trial, np.ndarray],
    sessions: Sequence[Mapping[str, Any]],
    reference: Mapping[str, Mapping[int, float]],
    source: str = "",
    coverage_target: float = 0.95,
    baseline: tuple[str, Sequence[Trial], Sequence[Mapping[str, Any]]] | None = None,
) -> str:
    """Write report.md, figure21.png and coverage_curves.png into ``out_dir``; the text.
    ``baseline`` is (name, trials, result rows) of an experiment to compare with."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table = cells(trials, rows, reference=reference, curves=curves)
    # Variants are compared in the team figures, each over the first (a radio over connected)
    comparisons = [] if any(t.variant for t in trials) else profile_comparisons(table)
    base_table: list[Cell] = []
    base_name = "baseline"
    if baseline is not None:
        base_name, base_trials, base_rows = baseline
        base_table = cells(base_trials, base_rows, reference=reference)
        comparisons += baseline_comparisons(table, base_table, name=base_name)
    ids = {t.id for t in trials}
    serial = sum(float(r["wall_s"]) for r in rows if r["trial_id"] in ids and r.get("wall_s"))
    text = render_markdown(
        table,
        title=title,
        source=source,
        matrix_wall_s=matrix_wall_s(sessions),
        serial_wall_s=serial or None,
        coverage_target=coverage_target,
        comparisons=comparisons,
        code=code_summary(sessions, ids),
    )
    if any(t.variant for t in trials):
        text += "\n![exploration time per variant](variants.png)\n"
        plot_tables(table, out_dir / "variants.png")
    atomic.write_text(out_dir / "report.md", text)
    plot_figure21(
        table,
        out_dir / "figure21.png",
        reference=reference,
        baseline=base_table,
        baseline_name=base_name,
    )
    plot_coverage_curves(curves, out_dir / "coverage_curves.png", target=coverage_target)
    return text
