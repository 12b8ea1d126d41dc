"""The paper's four claims (docs/model.md, "What the paper claims") tested on an experiment's outcomes.

Each claim is measured as effect sizes on makespans with 95% Welch intervals
(swarm.orchestrator.stats.contrast) and given a verdict from what the data say,
agreeing with the paper or not. Pure: outcomes in, dicts and Markdown out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swarm.orchestrator.experiments.paper import ALGORITHMS, NAMES, Outcome, Setting
from swarm.orchestrator.stats import contrast, proportion

CLAIMS = {
    1: "Noise does not hurt RTM; sometimes it helps.",
    2: "LA is more affected by noise than RTM: more time to clear.",
    3: "The maximum principle beats the strictly random method in most experiments.",
    4: "With dynamic Poisson arrivals, every load curve still goes to zero.",
}


@dataclass
class Claim:
    number: int
    measure: str
    effect: str  # the headline effect with its interval, as text
    verdict: str
    finding: str
    columns: tuple[str, ...] = ()
    rows: list[tuple] = field(default_factory=list)

    @property
    def text(self) -> str:
        return CLAIMS[self.number]


def _mode(s: Setting) -> str:
    return "static" if s.lambda0 == 0 else f"dyn {s.lambda0:g}"


def _ci(c: dict, digits: int = 1) -> str:
    lo, hi = c["ci95"]
    if lo is None:
        return f"{c['estimate']:+.{digits}f} (no interval: one run)"
    return f"{c['estimate']:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def _pooled(terms: Sequence[Sequence[tuple[Outcome, float]]]) -> dict:
    """The average over comparisons of sum(w * mean makespan), with its Welch interval.

    A setting used by several comparisons (a shared baseline) enters once with its
    summed weight, so the interval treats every sample as independent exactly once.
    """
    weights: dict[Setting, float] = {}
    samples: dict[Setting, np.ndarray] = {}
    for term in terms:
        for o, w in term:
            weights[o.setting] = weights.get(o.setting, 0.0) + w / len(terms)
            samples[o.setting] = o.makespan
    keys = [k for k in weights if weights[k] != 0]
    if not keys:
        return {"estimate": 0.0, "ci95": [0.0, 0.0], "significant": False}
    return contrast([samples[k] for k in keys], [weights[k] for k in keys])


def _resolution(widths: dict[str, list[dict]]) -> str:
    """How large an effect the intervals can resolve, per selection rule."""
    spans = []
    for rule, cs in sorted(widths.items()):
        halves = [(c["ci95"][1] - c["ci95"][0]) / 2 for c in cs if c["ci95"][0] is not None]
        if halves:
            spans.append(f"{rule}: ±{min(halves):.1f} to ±{max(halves):.1f} ticks")
    if not spans:
        return ""
    return (
        " Interval half-widths (" + "; ".join(spans) + "): smaller effects are not resolved "
        "with this many runs."
    )


def _sig(c: dict, sign: int) -> bool:
    return bool(c["significant"]) and c["estimate"] * sign > 0


def _untested(number: int, why: str) -> Claim:
    return Claim(number, why, "-", "not tested", f"The grid has no data for this claim: {why}.")


def noise_on_rtm(by: dict[Setting, Outcome]) -> Claim:
    """Claim 1: RTM makespan at each noise > 0 minus at noise 0, per rule and mode."""
    terms, rows, hurt, helped, widths = [], [], [], [], {}
    for s, o in sorted(by.items()):
        base = by.get(Setting(s.algorithm, s.selection, 0.0, s.lambda0))
        if s.algorithm != "threshold" or s.noise == 0 or base is None:
            continue
        c = contrast([o.makespan, base.makespan], (1, -1))
        terms.append([(o, 1.0), (base, -1.0)])
        widths.setdefault(s.selection, []).append(c)
        rel = c["estimate"] / base.makespan.mean()
        where = f"{s.selection}, {_mode(s)}, noise {s.noise:g}"
        (hurt if _sig(c, 1) else helped if _sig(c, -1) else []).append(where)
        rows.append(
            (
                s.selection,
                _mode(s),
                f"{s.noise:g}",
                f"{base.makespan.mean():.1f}",
                f"{o.makespan.mean():.1f}",
                _ci(c),
                f"{rel:+.0%}",
                _word(c, "hurts", "helps"),
            )
        )
    if not terms:
        return _untested(1, "needs RTM at noise 0 and at some noise > 0")
    pooled, n = _pooled(terms), len(terms)
    if not hurt:
        verdict = "supported" if helped else "partly supported"
        faster = (
            f"significantly faster in {len(helped)} ({'; '.join(helped)})"
            if helped
            else "never significantly faster either"
        )
        finding = f"Noise never made RTM significantly slower ({n} comparisons); {faster}."
        if not helped:
            finding += " The 'no harm' half holds; the 'sometimes helps' half is not seen."
    else:
        verdict = "not supported" if len(hurt) > n / 2 else "partly supported"
        finding = (
            f"Noise made RTM significantly slower in {len(hurt)} of {n} comparisons "
            f"({'; '.join(hurt)}), faster in {len(helped)}"
            + (f" ({'; '.join(helped)})" if helped else "")
            + f", with no clear difference in the other {n - len(hurt) - len(helped)}."
        )
    finding += _resolution(widths)
    return Claim(
        1,
        f"RTM makespan(noise) - makespan(noise 0), ticks; mean over {n} comparisons",
        _ci(pooled),
        verdict,
        finding,
        ("rule", "mode", "noise", "at 0", "at noise", "difference [95% CI]", "relative", "reading"),
        rows,
    )


def la_vs_rtm(by: dict[Setting, Outcome]) -> Claim:
    """Claim 2: (LA increase with noise) - (RTM increase with noise), per rule, mode, noise."""
    terms, rows, more, less, widths, changes = [], [], 0, 0, {}, []
    for s, la in sorted(by.items()):
        if s.algorithm != "automata" or s.noise == 0:
            continue
        la0 = by.get(Setting("automata", s.selection, 0.0, s.lambda0))
        rtm = by.get(Setting("threshold", s.selection, s.noise, s.lambda0))
        rtm0 = by.get(Setting("threshold", s.selection, 0.0, s.lambda0))
        if la0 is None or rtm is None or rtm0 is None:
            continue
        c = contrast([la.makespan, la0.makespan, rtm.makespan, rtm0.makespan], (1, -1, -1, 1))
        terms.append([(la, 1.0), (la0, -1.0), (rtm, -1.0), (rtm0, 1.0)])
        widths.setdefault(s.selection, []).append(c)
        more, less = more + _sig(c, 1), less + _sig(c, -1)
        la_rel = la.makespan.mean() / la0.makespan.mean() - 1
        rtm_rel = rtm.makespan.mean() / rtm0.makespan.mean() - 1
        changes.append((la_rel, rtm_rel))
        rows.append(
            (
                s.selection,
                _mode(s),
                f"{s.noise:g}",
                f"{la_rel:+.0%}",
                f"{rtm_rel:+.0%}",
                _ci(c),
                _word(c, "LA more affected", "RTM more affected"),
            )
        )
    if not terms:
        return _untested(2, "needs LA and RTM, each at noise 0 and at some noise > 0")
    pooled, n = _pooled(terms), len(terms)
    if _sig(pooled, 1):
        verdict = "supported"
    elif _sig(pooled, -1):
        verdict = "not supported (the opposite)"
    else:
        verdict = "inconclusive"
    finding = (
        f"On average over {n} comparisons, noise added {pooled['estimate']:+.1f} ticks more to "
        f"LA's makespan than to RTM's ({_ci(pooled)}). Individually, LA was significantly more "
        f"affected in {more}, RTM in {less}, and the difference was within the run-to-run "
        f"spread in {n - more - less}. Relative to noise 0, LA's mean makespan changed by "
        f"{min(c[0] for c in changes):+.1%} to {max(c[0] for c in changes):+.1%}, RTM's by "
        f"{min(c[1] for c in changes):+.1%} to {max(c[1] for c in changes):+.1%}."
    )
    finding += _resolution(widths)
    return Claim(
        2,
        f"(LA increase) - (RTM increase) of makespan with noise, ticks; mean over {n} comparisons",
        _ci(pooled),
        verdict,
        finding,
        (
            "rule",
            "mode",
            "noise",
            "LA change",
            "RTM change",
            "difference of differences [95% CI]",
            "reading",
        ),
        rows,
    )


def max_vs_random(by: dict[Setting, Outcome]) -> Claim:
    """Claim 3: random - max makespan per configuration; count where max is significantly better."""
    terms, rows, max_wins, random_wins = [], [], 0, 0
    tally: dict[str, list[int]] = {}  # algorithm -> [max better, random better, comparisons]
    for s, mx in sorted(by.items()):
        rnd = by.get(Setting(s.algorithm, "random", s.noise, s.lambda0))
        if s.selection != "max" or rnd is None:
            continue
        c = contrast([rnd.makespan, mx.makespan], (1, -1))
        terms.append([(rnd, 1.0), (mx, -1.0)])
        max_wins, random_wins = max_wins + _sig(c, 1), random_wins + _sig(c, -1)
        t = tally.setdefault(NAMES[s.algorithm], [0, 0, 0])
        t[0], t[1], t[2] = t[0] + _sig(c, 1), t[1] + _sig(c, -1), t[2] + 1
        rows.append(
            (
                NAMES[s.algorithm],
                _mode(s),
                f"{s.noise:g}",
                f"{mx.makespan.mean():.1f}",
                f"{rnd.makespan.mean():.1f}",
                _ci(c),
                _word(c, "max better", "random better"),
            )
        )
    if not terms:
        return _untested(3, "needs both selection rules")
    n = len(terms)
    verdict = "supported" if max_wins > n / 2 else "not supported"
    finding = (
        f"The maximum rule cleared significantly faster in {max_wins} of {n} configurations, "
        f"the random rule in {random_wins}; no clear difference in {n - max_wins - random_wins}. "
        + "; ".join(
            f"{alg}: max better in {t[0]}/{t[2]}, random better in {t[1]}/{t[2]}"
            for alg, t in sorted(tally.items())
        )
        + "."
    )
    return Claim(
        3,
        f"random - max makespan, ticks; configurations where max is significantly "
        f"better: {max_wins}/{n}",
        f"{max_wins}/{n}; mean {_ci(_pooled(terms))}",
        verdict,
        finding,
        ("algorithm", "mode", "noise", "max", "random", "random - max [95% CI]", "reading"),
        rows,
    )


def dynamic_clears(by: dict[Setting, Outcome], max_ticks: int) -> Claim:
    """Claim 4: the fraction of dynamic runs cleared, and their final loads."""
    dyn = [o for s, o in sorted(by.items()) if s.lambda0 > 0]
    if not dyn:
        return _untested(4, "needs dynamic settings")
    cleared = int(sum(o.cleared.sum() for o in dyn))
    total = int(sum(o.cleared.size for o in dyn))
    frac = proportion(cleared, total)
    final = np.concatenate([o.final_loads.sum(axis=1) for o in dyn])
    rows = [
        (
            NAMES[o.setting.algorithm],
            o.setting.selection,
            f"{o.setting.lambda0:g}",
            f"{o.setting.noise:g}",
            f"{int(o.cleared.sum())}/{o.cleared.size}",
            f"{o.final_loads.sum(axis=1).mean():.1f}",
            f"{o.makespan.mean():.1f}",
        )
        for o in dyn
    ]
    effect = (
        f"{cleared}/{total} = {frac['estimate']:.1%} [{frac['ci95'][0]:.1%}, {frac['ci95'][1]:.1%}]"
    )
    if cleared == total:
        verdict = "supported"
        finding = f"Every one of the {total} dynamic runs cleared: all loads reached 0."
    else:
        verdict = "not supported" if cleared < total / 2 else "partly supported"
        stuck = [
            f"{o.setting.label()} ({int((~o.cleared).sum())})" for o in dyn if not o.cleared.all()
        ]
        finding = (
            f"{total - cleared} of {total} dynamic runs still had load after {max_ticks} ticks "
            f"(mean final load {final.mean():.1f}, max {final.max():.0f}): {'; '.join(stuck)}."
        )
    return Claim(
        4,
        "fraction of dynamic runs cleared (Wilson 95% CI) and their final loads",
        effect,
        verdict,
        finding,
        (
            "algorithm",
            "rule",
            "lambda0",
            "noise",
            "cleared",
            "final load (mean)",
            "makespan (mean)",
        ),
        rows,
    )


def _word(c: dict, positive: str, negative: str) -> str:
    if c["significant"] is None:
        return "one run: no interval"
    if _sig(c, 1):
        return positive
    return negative if _sig(c, -1) else "no clear difference"


def evaluate(outcomes: Sequence[Outcome], max_ticks: int) -> list[Claim]:
    """The paper's claims, on the paper's policies only (others run beside them: results.csv)."""
    by = {o.setting: o for o in outcomes if o.setting.algorithm in ALGORITHMS}
    return [noise_on_rtm(by), la_vs_rtm(by), max_vs_random(by), dynamic_clears(by, max_ticks)]
