"""``mrta audit``: does the recording follow from its own configuration and the hubs' decisions?

The world is rebuilt from the recorded configuration and seed (its package stream and travel samples
are pure functions of them) and run by the clock loop every transport runs
(:func:`world.clock.run_world`), over one more transport: the recorded decisions (the hubs' recorded
proposals, played back round by round). Every recorded report must then be what the world would have
sent (same packages, same arrivals and outcomes, same idle drones), the rounds of every tick must end
where the recorded commit says, every recorded dispatch must be one the world allows (an idle drone of
that hub, a revealed package in its region), and the recorded results (outcomes, dispatches, rounds)
must be what the world accounts. The first divergence is named by its topic, log time, trial and tick.

Invariants checked besides: every package ends exactly once; no drone is sent while away (so never on
two packages); no delivery is counted twice; every package a hub proposed had been reported to that
hub (a hub that chose a package it was never sent heard something it should not have); and, if the
recording carries the router's configuration, its access control is exactly the one derived from the
recorded graph (under a graph schedule: the rules of every period of the recorded schedule). Under a
graph schedule, also: each period was announced at its first tick with the schedule's edges and gamma,
and every hub message travelled on the keys of its tick's period.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field

from agents import setup
from agents.policy import Policy, withholds
from agents.registry import make_policy, spec
from comms.bus import acl, wire
from comms.recording.read import Recorded, Recording
from world.clock import run_world
from world.comm_schedule import CommSchedule
from world.config import SimulationConfig
from world.messages import Commit, Proposal, TickReport
from world.quiet import Quiet
from world.results import EpisodeResult
from world.world import World, drone_hubs, impossible_proposal


@dataclass
class Check:
    name: str
    ok: bool
    detail: str = ""


@dataclass
class AuditReport:
    checks: list[Check] = field(default_factory=list)
    divergence: str | None = None

    @property
    def ok(self) -> bool:
        return self.divergence is None and all(c.ok for c in self.checks)

    def add(self, name: str, ok: bool, detail: str = "") -> None:
        self.checks.append(Check(name, ok, detail))


def _where(m: Recorded, trial: int, t: int) -> str:
    return f"{m.topic} at log time {m.log_time} (trial {trial}, tick {t})"


class Divergence(Exception):
    """The first recorded message that does not follow from the configuration and the decisions."""


class _Ended(Exception):
    """The recording stops before the trial does (a run stopped early, a file cut short)."""


@dataclass
class Findings:
    """What the invariants found, over all trials (the first few of each are reported)."""

    illegal: list[str] = field(default_factory=list)  # dispatches outside a hub's action set
    unknown: list[str] = field(default_factory=list)  # packages chosen by a hub that was never sent them
    double: list[str] = field(default_factory=list)  # packages not ending exactly once, deliveries counted twice


class RecordedRun:
    """A recording's world-side messages, indexed by trial, tick, hub and round."""

    def __init__(self, rec: Recording, config: SimulationConfig) -> None:
        self.ticks = {(m.trial, m.t, m.hub): (r, m) for r, m in rec.of(wire.TickReportMsg)}
        self.commits = {(m.trial, m.t): (r, m) for r, m in rec.of(wire.CommitMsg)}
        hub_of = drone_hubs(config.drones, config.depots)
        self.proposals: dict[tuple[int, int, int, int], wire.ProposalMsg] = {}
        for _, m in rec.of(wire.ProposalMsg):  # the first the world could take, as the world does
            if impossible_proposal(m.hub, m.choices, hub_of) is None:
                self.proposals.setdefault((m.trial, m.t, m.hub, m.round), m)
        self.results = {m.trial: (r, m) for r, m in rec.of(wire.ResultsMsg)}
        self.trials = sorted({m.trial for _, m in rec.of(wire.EpisodeStart)})


class RecordedDecisions:
    """Transport of :func:`world.clock.run_world` whose hubs are a recording: every report the world
    sends is checked against the recorded one, and the hubs' recorded proposals are played back
    round by round; the rounds end by the world's own rule, and must end where the recorded commit
    says. Hubs out of a tick are those the recording names (who was alive is not the model's to say)."""

    def __init__(self, run: RecordedRun, trial: int, world: World, findings: Findings, graph: CommSchedule,
                 policy: Policy) -> None:
        self._run = run
        self._quiet = Quiet(graph, list(range(1, world.n_hubs + 1)), withhold=withholds(policy))
        self._trial = trial
        self._world = world
        self._findings = findings
        self._hubs = range(1, world.n_hubs + 1)
        self._sent: dict[int, set[int]] = {h: set() for h in self._hubs}  # packages reported to each hub
        self._absent: frozenset[int] = frozenset()  # out of the tick from its start
        self._quiet_now: set[int] = set()  # cannot plan at the tick: no proposal read (the world reads none)
        self._commit: tuple[Recorded, wire.CommitMsg] | None = None

    def send_reports(self, reports: list[TickReport]) -> None:
        trial, t = self._trial, reports[0].t
        self._commit = self._run.commits.get((trial, t))
        if self._commit is None:
            if trial in self._run.results or t == 0:
                raise Divergence(f"no commit recorded for trial {trial}, tick {t}")
            raise _Ended
        recorded = [self._run.ticks.get((trial, t, r.hub)) for r in reports]
        # who was out of the tick, as its reports say (or its commit, when all of them were withheld)
        absent = next((found[1].absent for found in recorded if found is not None), self._commit[1].absent)
        self._absent = frozenset(absent)
        withheld = self._quiet.withheld(reports, absent)
        sent = []  # the world's reports, resyncs as recorded
        checked = []
        for r, found in zip(reports, recorded):
            if found is None:
                if r.hub not in withheld:
                    raise Divergence(f"no report recorded for hub {r.hub} at trial {trial}, tick {t}")
                sent.append(r)
                continue
            rec_msg, msg = found
            expected = wire.TickReportMsg.of(trial, r._replace(absent=msg.absent), previous=msg.previous,
                                             quiet=msg.quiet)
            if msg != expected:  # a resync after the hub came back: everything it senses and may know now
                r = self._world.resync(r)
                expected = wire.TickReportMsg.of(trial, r._replace(absent=msg.absent), previous=msg.previous,
                                                 quiet=msg.quiet)
            if msg != expected:
                raise Divergence(f"{_where(rec_msg, trial, t)}: recorded {msg.model_dump_json()[:300]} "
                                 f"but the world sends {expected.model_dump_json()[:300]}")
            self._sent[r.hub] |= {k.id for k in r.new_tasks}
            sent.append(r)
            checked.append((rec_msg, msg, r))
        self._quiet_now, quiet = self._quiet.tick(sent)
        for rec_msg, msg, r in checked:
            # the hubs named quiet must be ones that cannot plan; a recording made before reports named
            # them names none (naming fewer only makes a hub wait for empty proposals)
            if not set(msg.quiet) <= set(quiet.get(r.hub, ())):
                raise Divergence(f"{_where(rec_msg, trial, t)}: recorded quiet hubs {list(msg.quiet)}, but of "
                                 f"those hub {r.hub} may know of, only {list(quiet.get(r.hub, ()))} cannot plan")

    def proposals(self, t: int, r: int) -> dict[int, Proposal]:
        assert self._commit is not None
        commit = self._commit[1]
        last = r == commit.rounds
        absent = frozenset(commit.absent) if last else self._absent
        # decisions only: a recorded planning time is a hub's claim (the world bounded it by what it
        # measured; a forged one could even overflow the step's sum)
        out = absent | self._quiet_now
        heard = {h: p.core()._replace(planning_s=0.0) for h in self._hubs
                 if h not in out and (p := self._run.proposals.get((self._trial, t, h, r))) is not None}
        if last:  # the tick's dispatches
            for h, proposal in heard.items():
                for drone, task in proposal.choices:
                    why = self._world.check_dispatch(h, drone, task, t)
                    if why is not None:
                        self._findings.illegal.append(f"trial {self._trial} tick {t} hub {h}: {why}")
                    if task not in self._sent[h]:
                        self._findings.unknown.append(
                            f"trial {self._trial} tick {t}: hub {h} chose package {task} it was never sent")
        return heard

    def next_round(self, t: int, r: int) -> None:
        pass

    def commit(self, commit: Commit) -> None:
        assert self._commit is not None
        rec_msg, msg = self._commit
        if commit.rounds != msg.rounds:
            raise Divergence(f"{_where(rec_msg, self._trial, commit.t)}: recorded {msg.rounds} round(s), but the "
                             f"recorded proposals end the rounds after {commit.rounds}")


def _check_results(run: RecordedRun, trial: int, result: EpisodeResult, findings: Findings) -> None:
    if trial not in run.results:
        return
    rec_msg, msg = run.results[trial]
    mine = wire.ResultsMsg.of(trial, result)
    if (mine.outcomes, mine.delivered, mine.wasted_trips, mine.dispatches, mine.rounds, mine.welfare) != (
            msg.outcomes, msg.delivered, msg.wasted_trips, msg.dispatches, msg.rounds, msg.welfare):
        raise Divergence(f"{rec_msg.topic} at log time {rec_msg.log_time} (trial {trial}): "
                         "the recorded results differ from the world's")
    if sorted(o.task for o in msg.outcomes) != list(range(msg.packages)):
        findings.double.append(f"trial {trial}: packages do not end exactly once")
    delivered = [o.task for o in msg.outcomes if o.delivered]
    if len(delivered) != len(set(delivered)) or len(delivered) != msg.delivered:
        findings.double.append(f"trial {trial}: a delivery is counted twice")


def audit(rec: Recording) -> AuditReport:
    report = AuditReport()
    config = rec.config()
    info = rec.info()
    assert info is not None  # config() refused a recording without one
    keys = wire.Keys(info.run)
    run = RecordedRun(rec, config)
    findings = Findings()
    policy = make_policy(config)
    max_rounds = policy.max_rounds
    for trial in run.trials:
        world = setup.world(config, trial)
        try:
            decisions = RecordedDecisions(run, trial, world, findings, config.comm_schedule(), policy)
            result = run_world(world, decisions, config.horizon, max_rounds, welfare=setup.step_welfare(config, world))
            _check_results(run, trial, result, findings)
        except _Ended:
            continue
        except Divergence as e:
            report.divergence = str(e)
            break
    report.add("every recorded report, dispatch and result follows from the configuration and decisions",
               report.divergence is None)
    for name, found in (("every package ends exactly once; no delivery counted twice", findings.double),
                        ("no drone dispatched while away or outside its action set", findings.illegal),
                        ("every package a hub chose had been sent to it", findings.unknown)):
        report.add(name, not found, "; ".join(found[:3]))
    misplaced = rec.misplaced()  # left out of everything above (Recording.of reads only what a key carries)
    report.add("every message travels on a key that carries its kind", not misplaced,
               "; ".join(f"{m.topic} at log time {m.log_time}: {why}" for m, why in misplaced))
    router = rec.metadata.get("mrta.router")
    if router is not None:
        recorded = json.loads(router["config"])
        recorded_acl = recorded.get("access_control") or {}
        # a run over TLS also matches certificates; one with sites also grants the other sites' routers
        tls = bool(recorded.get("transport", {}).get("link", {}).get("tls"))
        sites = 1 + sum(1 for s in recorded_acl.get("subjects", []) if s.get("id", "").startswith("router"))
        expected_acl = acl.access_control(config.comm_schedule(), keys, planner=spec(config.policy).global_view,
                                          tls=tls, peers=[acl.router_name(k) for k in range(2, sites + 1)])
        report.add("the router's ACL is the one derived from the recorded graph", recorded_acl == expected_acl)
    if config.schedule:
        schedule_checks(rec, config, report)
    return report


def schedule_checks(rec: Recording, config, report: AuditReport) -> None:
    """A graph schedule's announcements and keys against the recorded configuration's schedule."""
    comm = config.comm_schedule()
    changes = {(m.trial, m.period): m for _, m in rec.of(wire.GraphChangeMsg)}
    reached: defaultdict[int, int] = defaultdict(lambda: -1)  # per trial, the last tick reported
    for _, m in rec.of(wire.TickReportMsg):
        reached[m.trial] = max(reached[m.trial], m.t)
    wrong = []
    for trial in sorted({m.trial for _, m in rec.of(wire.EpisodeStart)}):
        for p in comm.periods:
            if p.start > reached[trial]:
                break
            expected = wire.GraphChangeMsg(trial=trial, t=p.start, period=p.index, edges=p.edges, gamma=p.gamma)
            if changes.get((trial, p.index)) != expected:
                wrong.append(f"trial {trial} period {p.index} (tick {p.start}): "
                             + ("not announced" if (trial, p.index) not in changes else "edges or gamma differ"))
    report.add("every graph period was announced at its first tick with the schedule's edges and gamma",
               not wrong, "; ".join(wrong[:3]))
    hub_kinds: tuple[type[wire.HubStatusMsg | wire.ProposalMsg], ...] = (wire.HubStatusMsg, wire.ProposalMsg)
    misplaced = [f"{r.topic} carries tick {m.t} (period {comm.period(m.t)})"
                 for model in hub_kinds for r, m in rec.of(model)
                 if wire.Keys.period_of(r.topic) != comm.period(m.t)]
    report.add("every hub message travelled on the keys of its tick's graph period", not misplaced,
               "; ".join(misplaced[:3]))
