"""``mrta plot``: a map and a timeline of one trial of a recording, as PNG.

The map: the city's extent (the Halton points' hull), the hubs with their sensing circles, every
package coloured by its outcome, and every flight (hub to package) dispatched. The timeline: per step,
the packages open, the drones away from their hub, and the late packages so far. The packages come
from the recorded configuration and seed (the package stream is a pure function of them), their
fates from the world's recorded results, the flights from the committed proposals, the idle drones
from the reports. Under a graph schedule the timeline shades each graph period (as the world announced
it) and writes its gamma.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

from agents import setup  # noqa: E402
from comms.bus import wire  # noqa: E402
from comms.recording.read import Recording  # noqa: E402
from world.config import ConfigError  # noqa: E402
from world.scenario import city_map  # noqa: E402
from world.viz import COLOURS, circle  # noqa: E402


def _trial_data(rec: Recording, trial: int):
    config = rec.config()
    results = {m.trial: m for _, m in rec.of(wire.ResultsMsg)}
    if trial not in results:
        raise ConfigError(f"{rec.path}: no results recorded for trial {trial} (recorded: "
                          f"{', '.join(map(str, sorted(results))) or 'none'})")
    tasks = setup.world(config, trial).tasks
    commits = {m.t: m.rounds for _, m in rec.of(wire.CommitMsg) if m.trial == trial}
    flights = [(p.hub, task, p.t) for _, p in rec.of(wire.ProposalMsg)
               if p.trial == trial and p.hub <= config.depots and commits.get(p.t) == p.round
               for _, task in p.choices if task < len(tasks)]
    idle = np.zeros(config.horizon)
    for _, r in rec.of(wire.TickReportMsg):
        if r.trial == trial and r.t < config.horizon:
            idle[r.t] += len(r.idle)
    return config, tasks, results[trial], flights, idle


def draw_map(rec: Recording, out: Path, trial: int = 0) -> Path:
    config, tasks, result, flights, _ = _trial_data(rec, trial)
    hubs = setup.scenario(config).hubs
    fig, ax = plt.subplots(figsize=(8, 8), dpi=100)
    pts = city_map().points
    hull = ConvexHull(pts[:, ::-1])
    ring = np.append(hull.vertices, hull.vertices[0])
    ax.fill(pts[ring, 1], pts[ring, 0], color="#eeeeee", zorder=0, label="city (Halton points' extent)")
    for lat, lon in hubs:
        ring_ll = np.array(circle(lat, lon, config.sensing_radius_km))
        ax.plot(ring_ll[:, 0], ring_ll[:, 1], color=COLOURS["hub"], lw=0.8, alpha=0.6)
    for hub, task, _ in flights:
        k = tasks[task]
        ax.plot([hubs[hub - 1, 1], k.lon], [hubs[hub - 1, 0], k.lat], color="#999999", lw=0.4, alpha=0.5, zorder=1)
    delivered = {o.task for o in result.outcomes if o.delivered}
    for state, colour in (("delivered", COLOURS["delivered"]), ("late", COLOURS["late"])):
        sel = [k for k in tasks if (k.id in delivered) == (state == "delivered")]
        ax.scatter([k.lon for k in sel], [k.lat for k in sel], s=14, color=colour, zorder=3,
                   label=f"{state} ({len(sel)})")
    ax.scatter(hubs[:, 1], hubs[:, 0], marker="s", s=60, color=COLOURS["hub"], zorder=4, label="hubs (5 km regions)")
    for h, (lat, lon) in enumerate(hubs, 1):
        ax.annotate(str(h), (lon, lat), xytext=(4, 4), textcoords="offset points", fontsize=9)
    ax.set_aspect(1 / np.cos(np.radians(hubs[:, 0].mean())))
    ax.set_xlabel("longitude")
    ax.set_ylabel("latitude")
    ax.set_title(f"{config.policy} on {config.graph} graph{' with a schedule' if config.schedule else ''}, "
                 f"trial {trial}: "
                 f"{result.packages - result.delivered} of {result.packages} late, {len(flights)} flights")
    ax.legend(loc="lower left", fontsize=8)
    path = out / f"map-trial{trial}.png"
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def _periods(ax, rec: Recording, trial: int, horizon: int) -> None:
    """The graph periods the world announced in this trial, shaded in turn, each with its gamma."""
    changes = sorted((m.t, m.period, m.gamma) for _, m in rec.of(wire.GraphChangeMsg) if m.trial == trial)
    for i, (start, period, gamma) in enumerate(changes):
        end = changes[i + 1][0] if i + 1 < len(changes) else horizon
        ax.axvspan(start, end, color="#dde6f0" if i % 2 == 0 else "#f4f4f4", zorder=0,
                   label="graph periods (shaded in turn)" if i == 0 else None)
        ax.annotate(f"p{period}: $\\gamma$={gamma}", (start, 1.0), xycoords=("data", "axes fraction"), xytext=(2, 2),
                    textcoords="offset points", fontsize=7, color="#445566")


def draw_timeline(rec: Recording, out: Path, trial: int = 0) -> Path:
    config, tasks, result, _, idle = _trial_data(rec, trial)
    done = {o.task: o.time for o in result.outcomes if o.delivered}
    t = np.arange(config.horizon)
    open_ = [sum(1 for k in tasks if k.reveal <= s and k.deadline >= s and done.get(k.id, np.inf) > s) for s in t]
    late = [sum(1 for k in tasks if k.deadline < s and k.id not in done) for s in t]
    fig, ax = plt.subplots(figsize=(10, 4), dpi=100)
    ax.plot(t, open_, label="packages open", color=COLOURS["open"])
    ax.plot(t, config.drones - idle, label="drones away from their hub", color=COLOURS["drone"])
    ax.plot(t, late, label="late packages so far", color=COLOURS["late"])
    _periods(ax, rec, trial, config.horizon)
    ax.set_xlabel("step (minutes)")
    ax.set_ylabel("count")
    ax.set_title(f"{config.policy}, {config.depots} hubs, {config.drones} drones, trial {trial}",
                 pad=14 if config.schedule else None)
    ax.legend()
    ax.grid(alpha=0.3)
    path = out / f"timeline-trial{trial}.png"
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
