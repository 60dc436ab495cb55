"""The reference implementations' behaviour, as named switches (a ``[reference]`` table).

The paper's text is the specification; the public reference code differs from it in places
(``shared/docs/reference-notes.md``). Each difference that can be expressed cleanly is one switch here,
off by default, implemented where the behaviour lives (world/ for geometry and travel, the policy for
its own defect). ``--reference-compat`` turns every switch on; the ablation sweep
(``comms/experiments/sweeps/ablation.toml``) measures what each one changes.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

_ALL = ("ibr", "edd", "hungarian", "scoba")


class ReferenceCompat(BaseModel):
    """One switch per reference behaviour; the order of the fields is the ablation's cumulative order
    (the world's geometry and travel first, then the planners')."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    travel_matrix_order: bool = Field(False, description="the paper code's Halton point order paired with the "
                                      "matrix in its original order, only the 28 points whose matrix rows have no "
                                      "unreachable entry (nearest-point lookups read other points' rows)")
    snap_in_degrees: bool = Field(False, description="nearest Halton point by Euclidean distance in raw degrees "
                                  "(the references' ball tree), not in kilometres")
    degrees_in_cos: bool = Field(False, description="distance 110.25 sqrt(dlat^2 + (dlon cos(lat))^2) km with lat in "
                                 "degrees passed to cos (east-west about 26 % too long): sensing regions and the "
                                 "same-point fallback")
    whole_minute_travel: bool = Field(False, description="each sampled flight leg rounded to whole minutes and "
                                      "floored at 1 minute (the reference world's sampler)")
    round_initial: bool = Field(False, description="round(1.5 n) initial packages (22 for 15 drones), not ceil (23)")
    planner_half_width: bool = Field(False, description="the policies read mu/3 as the Epanechnikov half-width "
                                     "(the reference planner; its world samples it as the standard deviation)")
    at_least_one_welfare: bool = Field(False, description="IBR's welfare: probability that at least one assigned "
                                       "drone succeeds, not the max over them (whatever `welfare` says)")
    absolute_deadline_p: bool = Field(False, description="Hungarian and SCoBA weigh F(deadline) instead of "
                                      "F(deadline - t): every p tends to 1 as time passes")
    edd_ignores_p: bool = Field(False, description="EDD takes any package in its hub's region, even one it cannot "
                                "reach in time (the paper's Python code checks the range, not p)")
    edd_latest_deadline: bool = Field(False, description="EDD takes the latest deadline (SCoBA.jl's loop without "
                                      "a break; the paper's Python code takes the earliest)")
    scoba_unit_backup: bool = Field(False, description="SCoBA's back-up: a success outcome is worth "
                                    "max(reward, 1 + its continuation), not reward + continuation")

    def reads(self, switch: str, policy: str) -> bool:
        """Whether the switch is on and the policy is one it can change (:data:`POLICIES`)."""
        return getattr(self, switch) and policy in POLICIES[switch]

    def for_policy(self, policy: str) -> ReferenceCompat:
        """The same switches with those the policy never reads turned off (equal configurations then
        share one cache entry, and a switch's effect on a policy it does not touch is exactly 0)."""
        return self.model_copy(update={k: self.reads(k, policy) for k in type(self).model_fields})

    def on(self) -> list[str]:
        return [k for k in type(self).model_fields if getattr(self, k)]


SWITCHES: tuple[str, ...] = tuple(ReferenceCompat.model_fields)
POLICIES: dict[str, tuple[str, ...]] = {k: _ALL for k in SWITCHES} | {
    "at_least_one_welfare": ("ibr",),
    "absolute_deadline_p": ("hungarian", "scoba"),
    "edd_ignores_p": ("edd",),
    "edd_latest_deadline": ("edd",),
    "scoba_unit_backup": ("scoba",),
}
"""Which policies each switch can change."""

ALL_ON = ReferenceCompat(**{k: True for k in SWITCHES})


def parse_switches(text: str) -> dict[str, bool]:
    """``--reference KEY[,KEY]``: the named switches on; an unknown name is a ValueError (one line)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in SWITCHES]
    if unknown:
        raise ValueError(f"unknown reference switch {unknown[0]!r} (known: {', '.join(SWITCHES)})")
    if not names:
        raise ValueError("--reference needs at least one switch name")
    return {n: True for n in names}
