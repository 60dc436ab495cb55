"""The sweeps' figures, laid out like the paper's (matplotlib, Agg canvas; PNG and SVG).

- ``late-and-time`` (Fig. 3): one column per panel; top, the mean fraction late of each policy with
  its 95 % confidence interval; bottom, the mean time per planning step on a log scale.
- ``late-boxes`` (Fig. 4): one row per panel; per graph, a box of the trials' fractions late per policy.
- ``efficiency-ratio`` (Fig. 5): per panel value, the efficiency ratio against gamma with its 95 %
  interval.
- ``ratio-to-first`` (issue 19): per panel, each value's efficiency ratio against the panel's first value
  (packages delivered in time, same seeds) with its 95 % interval, values in the file's order.
- ``poa-vs-gamma`` (issue 15): per graph, W / W* over its planning steps against gamma(G) (mean with
  the 95 % interval of the trials' means, the trials' 5th percentiles averaged, the minimum), with the
  valid-utility-game bound 1 / (1 + gamma) of :func:`world.optimum.poa_bound`.
- ``of-optimum`` (issue 15): one column per panel; per value, each policy's packages delivered as a
  fraction of the trials' clairvoyant optima (mean of the per-trial ratios, 95 % interval), and the
  share of trials proven optimal in the tick labels.
- ``ablation``: one column per policy; top, the fraction late as the reference behaviours are added
  one after another (95 % intervals), with the paper's code's figures as dashed lines; bottom, each
  behaviour's effect alone (paired difference against the paper's text, 95 % interval).
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from agents.registry import spec
from comms.experiments.ablation import Ablation
from comms.experiments.claims import SweepView, ratios_to_first
from comms.experiments.stats import Row, by_cell, cell_stats, efficiency_ratio, of_optimum
from comms.experiments.sweep import Sweep
from world.optimum import poa_bound
from world.summary import mean_sem, t95

DPI = 110


def _late_and_time(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    cells = by_cell(table)
    axes = fig.subplots(2, len(sweep.panels), squeeze=False)
    dodge = 0.06
    for col, panel in enumerate(sweep.panels):
        points = sweep.points(panel)
        labels = _labels(points)
        top, bottom = axes[0][col], axes[1][col]
        for i, policy in enumerate(sweep.policies):
            stats = [cell_stats(cells[(panel.name, v, policy, g)]) for v, g in points]
            x = [j + (i - (len(sweep.policies) - 1) / 2) * dodge for j in range(len(labels))]
            style = {"color": spec(policy).colour, "marker": "o", "ms": 4, "label": spec(policy).label}
            top.errorbar(x, [s.frac_late_mean for s in stats], yerr=[s.ci95 for s in stats], capsize=3, **style)
            bottom.plot(x, [s.step_time_mean_s for s in stats], **style)
        bottom.set_yscale("log")
        bottom.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        bottom.yaxis.set_major_formatter(FuncFormatter(_seconds))
        bottom.yaxis.set_minor_formatter(NullFormatter())
        for ax in (top, bottom):
            ax.set_xticks(range(len(labels)), labels)
            ax.grid(alpha=0.3)
        top.set_title(f"({chr(ord('a') + col)}) {panel.title}", fontsize=10)
        bottom.set_xlabel(panel.title)
    axes[0][0].set_ylabel("fraction late (mean, 95% CI)")
    axes[1][0].set_ylabel("time per planning step (mean)")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.96), ncol=len(sweep.policies),
               frameon=False)
    fig.subplots_adjust(top=0.86, wspace=0.3)


def _seconds(value: float, _position: int) -> str:
    return f"{value * 1e3:g} ms" if value >= 1e-3 else f"{value * 1e6:g} us"


def _labels(points: list[tuple[str, str]]) -> list[str]:
    """A panel's tick labels: its values, with the graph when a value runs under several."""
    values = [v for v, _ in points]
    return values if len(set(values)) == len(values) else [f"{v}\n{g}" for v, g in points]


def _late_boxes(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    cells = by_cell(table)
    axes = fig.subplots(len(sweep.panels), 1, squeeze=False)
    width = 0.8 / len(sweep.policies)
    for row, panel in enumerate(sweep.panels):
        ax = axes[row][0]
        points = sweep.points(panel)
        labels = _labels(points)
        for i, policy in enumerate(sweep.policies):
            data = [[r["frac_late"] for r in cells[(panel.name, v, policy, g)]] for v, g in points]
            positions = [j + (i - (len(sweep.policies) - 1) / 2) * width for j in range(len(labels))]
            boxes = ax.boxplot(data, positions=positions, widths=width * 0.9, patch_artist=True,
                               flierprops={"markersize": 2}, medianprops={"color": "black"})
            for box in boxes["boxes"]:
                box.set_facecolor(spec(policy).colour)
                box.set_alpha(0.8)
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlim(-0.5, len(labels) - 0.5)
        ax.set_title(f"({chr(ord('a') + row)}) {panel.title}", fontsize=10)
        ax.set_ylabel("fraction late")
        ax.grid(axis="y", alpha=0.3)
    fig.legend([Patch(color=spec(p).colour, alpha=0.8) for p in sweep.policies],
               [spec(p).label for p in sweep.policies], loc="upper center", bbox_to_anchor=(0.5, 0.96),
               ncol=len(sweep.policies), frameon=False)
    fig.subplots_adjust(top=0.86, hspace=0.4)


def _efficiency_ratio(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    cells = by_cell(table)
    axes = fig.subplots(1, len(sweep.panels), squeeze=False)
    for col, panel in enumerate(sweep.panels):
        ax = axes[0][col]
        for label, setting in panel.points():
            for policy in sweep.policies:
                reference = [r["delivered"] for r in cells[(panel.name, label, policy, sweep.full_communication)]]
                gammas, ratios = [], []
                for g in sweep.graphs_of(panel, setting):
                    cell_rows = cells[(panel.name, label, policy, g)]
                    gammas.append(cell_rows[0]["gamma"])
                    ratios.append(efficiency_ratio([r["delivered"] for r in cell_rows], reference))
                name = label if len(sweep.policies) == 1 else f"{label}, {spec(policy).label}"
                ax.errorbar(gammas, [q.value for q in ratios],
                            yerr=[[q.value - q.ci95_low for q in ratios], [q.ci95_high - q.value for q in ratios]],
                            marker="o", ms=4, capsize=3, label=name)
        ax.set_xlabel(r"information group number $\gamma(G)$")
        ax.set_ylabel("efficiency ratio")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.set_title(panel.title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)


def _ratio_to_first(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    view = SweepView(sweep, table)
    series = ratios_to_first(view)
    axes = fig.subplots(1, len(sweep.panels), squeeze=False, sharey=True)
    for col, panel in enumerate(sweep.panels):
        ax = axes[0][col]
        for i, policy in enumerate(sweep.policies):
            points = series[(panel.name, policy)]
            x = [j + 0.08 * i for j in range(len(points))]
            ratios = [r for _, _, r in points]
            ax.errorbar(x, [q.value for q in ratios],
                        yerr=[[q.value - q.ci95_low for q in ratios], [q.ci95_high - q.value for q in ratios]],
                        color=spec(policy).colour, marker="o", ms=4, capsize=3, ls="none", label=spec(policy).label)
            for xi, q in zip(x, ratios):
                ax.annotate(f"{q.value:.3f}", (xi, q.value), xytext=(6, -3), textcoords="offset points", fontsize=7)
        labels = [f"{v} (mean $\\gamma$ "
                  f"{view.cells[(panel.name, v, sweep.policies[0], g)][0].get('gamma_mean', 0):.1f})"
                  for v, g in view.points(panel)]
        ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
        ax.set_xticks(range(len(labels)), labels, fontsize=8, rotation=35, ha="right", rotation_mode="anchor")
        ax.set_ylabel(f"efficiency ratio vs {view.points(panel)[0][0]}")
        ax.set_title(panel.title, fontsize=10)
        ax.grid(alpha=0.3)
        if len(sweep.policies) > 1:
            ax.legend(fontsize=8)


def _poa_vs_gamma(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    cells = by_cell(table)
    axes = fig.subplots(1, len(sweep.panels), squeeze=False)
    for col, panel in enumerate(sweep.panels):
        ax = axes[0][col]
        points = sweep.points(panel)
        hubs = max(r["depots"] for (p, *_), rows in cells.items() if p == panel.name for r in rows)
        gammas = range(1, hubs + 1)
        ax.plot(gammas, [poa_bound(g) for g in gammas], "k--", lw=1, label=r"bound $1/(1+\gamma)$ (IBR equilibria)")
        for i, policy in enumerate(sweep.policies):
            at_gamma: dict[int, int] = {}
            for value, graph in points:
                cell_rows = [r for r in cells[(panel.name, value, policy, graph)] if r["poa_steps"] > 0]
                if not cell_rows:
                    continue
                gamma = cell_rows[0]["gamma"]
                # graphs of equal gamma side by side, each named
                x = gamma + 0.12 * at_gamma.get(gamma, 0) + 0.04 * i
                at_gamma[gamma] = at_gamma.get(gamma, 0) + 1
                steps = sum(r["poa_steps"] for r in cell_rows)
                mean = sum(r["poa_mean"] * r["poa_steps"] for r in cell_rows) / steps
                _, sem = mean_sem([r["poa_mean"] for r in cell_rows])
                colour = spec(policy).colour
                first = value == points[0][0]
                ax.errorbar([x], [mean], yerr=[t95(len(cell_rows)) * sem], color=colour, marker="o", ms=4, capsize=3,
                            label=f"{spec(policy).label}: mean over steps" if first else None)
                ax.plot([x], [sum(r["poa_p5"] for r in cell_rows) / len(cell_rows)], color=colour, marker="_", ms=9)
                ax.plot([x], [min(r["poa_min"] for r in cell_rows)], color=colour, marker="v", ms=4, ls="none")
                if i == 0:
                    ax.annotate(value, (x, 1.02), fontsize=7, rotation=90, ha="center", va="bottom")
        ax.plot([], [], color="0.3", marker="_", ms=9, ls="none", label="5th percentile (trials' mean)")
        ax.plot([], [], color="0.3", marker="v", ms=4, ls="none", label="minimum over all steps")
        ax.set_xlabel(r"information group number $\gamma(G)$")
        ax.set_ylabel(r"$W / W^*$ per planning step")
        ax.set_ylim(-0.02, 1.25)
        ax.set_xticks(list(gammas))
        ax.set_title(panel.title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")


def _of_optimum(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    cells = by_cell(table)
    axes = fig.subplots(1, len(sweep.panels), squeeze=False)
    dodge = 0.08
    for col, panel in enumerate(sweep.panels):
        ax = axes[0][col]
        points = sweep.points(panel)
        proven = []
        for i, policy in enumerate(sweep.policies):
            stats = [of_optimum(cells[(panel.name, v, policy, g)]) for v, g in points]
            shown = [(j, s) for j, s in enumerate(stats) if s is not None]
            x = [j + (i - (len(sweep.policies) - 1) / 2) * dodge for j, _ in shown]
            ax.errorbar(x, [s.fraction_mean for _, s in shown],
                        yerr=[[s.fraction_mean - s.fraction_ci95_low for _, s in shown],
                              [s.fraction_ci95_high - s.fraction_mean for _, s in shown]],
                        color=spec(policy).colour, marker="o", ms=4, capsize=3, ls="none", label=spec(policy).label)
            if i == 0:
                proven = [f"{s.proven_fraction:.0%} proven" if s is not None else "" for s in stats]
        ax.axhline(1.0, color="black", lw=0.8, ls="--")
        ax.set_xticks(range(len(points)), [f"{label}\n{p}" for label, p in zip(_labels(points), proven)])
        ax.set_xlabel(panel.title)
        ax.set_title(panel.title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("delivered / clairvoyant optimum (mean, 95% CI)")
    axes[0][0].legend(fontsize=8, loc="lower right")


def _ablation(fig: Figure, sweep: Sweep, table: list[Row]) -> None:
    ablation = Ablation(sweep, table)
    axes = fig.subplots(2, len(sweep.policies), squeeze=False, sharey="row")
    for col, policy in enumerate(sweep.policies):
        top, bottom = axes[0][col], axes[1][col]
        base = cell_stats(ablation.baseline(policy))
        steps = ablation.cumulative(policy)
        labels = [ablation.baseline_label] + [e.label for e in steps]
        colour = spec(policy).colour
        top.errorbar(range(len(labels)), [base.frac_late_mean] + [e.mean for e in steps],
                     yerr=[base.ci95] + [e.ci95 for e in steps], color=colour, marker="o", ms=4, capsize=3)
        for i, figure in enumerate(sweep.paper_code_late.get(policy, [])):
            top.axhline(figure, color="black", ls="--" if i == 0 else ":", lw=1,
                        label="paper's code" if i == 0 else "paper's code (other measurement)")
        top.set_xticks(range(len(labels)), labels, rotation=70, ha="right", fontsize=7)
        top.set_title(spec(policy).label, fontsize=10)
        top.grid(alpha=0.3)
        alone = ablation.alone(policy)
        y = range(len(alone))
        means = [e.effect["mean"] for e in alone]
        err = [[e.effect["mean"] - e.effect["ci95_low"] for e in alone],
               [e.effect["ci95_high"] - e.effect["mean"] for e in alone]]
        bottom.barh(y, means, xerr=err, color=colour, alpha=0.8, capsize=2)
        bottom.axvline(0.0, color="black", lw=0.8)
        bottom.set_yticks(y, [e.label for e in alone], fontsize=7)
        if col == 0:  # the row shares its y axis: inverting it twice would undo it
            bottom.invert_yaxis()
        bottom.set_xlabel("change in fraction late, alone (95% CI)", fontsize=8)
        bottom.grid(axis="x", alpha=0.3)
    axes[0][0].set_ylabel("fraction late (mean, 95% CI)")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.95), ncol=2, frameon=False)
    fig.subplots_adjust(top=0.88, hspace=0.75, wspace=0.15)


_LAYOUTS = {
    "late-and-time": (_late_and_time, lambda s: (3.4 * len(s.panels), 6.0)),
    "late-boxes": (_late_boxes, lambda s: (8.0, 3.4 * len(s.panels))),
    "efficiency-ratio": (_efficiency_ratio, lambda s: (6.5 * len(s.panels), 4.5)),
    "poa-vs-gamma": (_poa_vs_gamma, lambda s: (7.5 * len(s.panels), 5.0)),
    "ablation": (_ablation, lambda s: (3.6 * len(s.policies), 9.0)),
    "of-optimum": (_of_optimum,
                   lambda s: (max(4.5, 2.2 * max(len(s.points(p)) for p in s.panels)) * len(s.panels), 4.5)),
    "ratio-to-first": (_ratio_to_first, lambda s: (7.0 * len(s.panels), 4.5)),
}


def draw(sweep: Sweep, table: list[Row], paths: list[Path]) -> None:
    """The sweep's figure, written to each path (format from its suffix) beside it, then renamed."""
    layout, size = _LAYOUTS[sweep.figure]
    fig = Figure(figsize=size(sweep))
    FigureCanvasAgg(fig)
    layout(fig, sweep, table)
    fig.suptitle(sweep.title, fontsize=11)
    for path in paths:
        tmp = path.with_name(path.name + ".tmp")
        fig.savefig(tmp, format=path.suffix.lstrip("."), dpi=DPI, bbox_inches="tight")
        tmp.replace(path)
