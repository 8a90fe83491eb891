"""The paper's statistics: time per h:l state (rows A, R, T), stable performance, and a t-test per claim.

All tests are scipy.stats t-tests at the paper's 90% level (alpha 0.10), two-sided:
- Welch's two-sample test (ttest_ind, equal_var=False) between independent groups of trials;
- the paired test (ttest_rel) when both samples come from the same trials (two states or two periods of one
  trial, or a trial and the trial whose Q-tables it started from);
- the one-sample test (ttest_1samp) against Equation 5's T.
A claim of a difference is reproduced when p < alpha and the difference has the paper's sign; a claim of no
difference when p >= alpha. The paper's own Tables 1-4 are also checked with ttest_ind_from_stats (n = 20).
"""
from __future__ import annotations

import math
import warnings
from math import comb

import numpy as np
from scipy import stats as st

ALPHA = 0.10
PAPER_TRIALS = 20
GROUP_LABELS = {"vc": "A", "random": "R", "static": "S"}

# The paper's reported values (Dahl, Mataric, Sukhatme, Tables 1-4): mean and sd in % of the stable period, by h.
PAPER_TABLES = {
    "initial": {"table": "Table 1", "robots": 6,
                "A": {"mean": [0.1, 2.8, 19.3, 44.5, 27.6, 5.3, 0.4], "sd": [0.1, 1.7, 5.4, 6.0, 7.0, 2.6, 0.4]},
                "R": {"mean": [1.0, 7.4, 22.3, 33.7, 25.3, 9.3, 1.0], "sd": [0.6, 1.6, 1.5, 2.2, 1.6, 1.4, 0.6]},
                "T": [1.6, 9.4, 23.4, 31.2, 23.4, 9.4, 1.6]},
    "vacancy": {"table": "Table 2", "robots": 5,
                "A": {"mean": [0.3, 6.5, 35.7, 46.2, 10.4, 0.6], "sd": [0.3, 3.8, 9.0, 8.6, 4.7, 0.6]},
                "R": {"mean": [2.2, 13.9, 31.0, 32.9, 16.1, 2.8], "sd": [0.8, 2.6, 2.2, 2.3, 2.6, 0.4]},
                "T": [3.1, 15.6, 31.3, 31.3, 15.6, 3.1]},
    "no-vacancy": {"table": "Table 3", "robots": 5,
                   "A": {"mean": [0.3, 6.7, 34.6, 47.1, 10.5, 0.7], "sd": [0.3, 3.7, 9.2, 9.4, 3.8, 0.4]}},
    "swap": {"table": "Table 4", "robots": 5,
             "A": {"mean": [0.2, 5.4, 30.3, 48.7, 14.4, 0.9], "sd": [0.5, 3.9, 5.2, 6.1, 1.6, 0.3]}},
}


# ---------------------------------------------------------------- Equation 5
def equation5(m: int) -> list[float]:
    """T for h = 0..m: the share (%) of the 2^m equally likely assignments of m robots with h on the high circuit."""
    return [100.0 * comb(m, n) / 2 ** m for n in range(m + 1)]


def multinomial_t(m: int, circuits: int) -> dict[str, float]:
    """Equation 5 for any number of circuits: the share (%) of the circuits^m equally likely assignments of m robots
    that give each state (state_order's names); for two circuits equation5's numbers."""
    from tools.analysis.states import compositions

    shares = {}
    for counts in compositions(m, circuits):
        ways, left = 1, m
        for count in counts:
            ways, left = ways * comb(left, count), left - count
        shares[":".join(map(str, counts))] = 100.0 * ways / circuits ** m
    return shares


def state_names(robots: int) -> list[str]:
    return [f"{h}:{robots - h}" for h in range(robots + 1)]


# ---------------------------------------------------------------- descriptive
def describe(values) -> dict:
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    n = int(x.size)
    return {"mean": float(x.mean()) if n else None, "sd": float(x.std(ddof=1)) if n > 1 else None, "n": n}


def _finite(v) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            return fn(*args, **kw)


def welch(a, b) -> dict:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return {"test": "Welch t-test", "statistic": None, "p": None, "note": "needs 2+ trials per group"}
    r = _quiet(st.ttest_ind, a, b, equal_var=False)
    return {"test": "Welch t-test", "statistic": _finite(r.statistic), "p": _finite(r.pvalue)}


def paired(a, b) -> dict:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) != len(b) or len(a) < 2:
        return {"test": "paired t-test", "statistic": None, "p": None, "note": "needs 2+ paired trials"}
    r = _quiet(st.ttest_rel, a, b)
    return {"test": "paired t-test", "statistic": _finite(r.statistic), "p": _finite(r.pvalue)}


def one_sample(a, mu: float) -> dict:
    a = np.asarray(a, float)
    if len(a) < 2:
        return {"test": "one-sample t-test", "statistic": None, "p": None, "note": "needs 2+ trials"}
    r = _quiet(st.ttest_1samp, a, mu)
    return {"test": "one-sample t-test", "statistic": _finite(r.statistic), "p": _finite(r.pvalue)}


def welch_from_stats(m1: float, s1: float, m2: float, s2: float, n1: int = PAPER_TRIALS,
                     n2: int = PAPER_TRIALS) -> dict:
    r = _quiet(st.ttest_ind_from_stats, m1, s1, n1, m2, s2, n2, equal_var=False)
    return {"test": "Welch t-test from the table's mean and sd", "statistic": _finite(r.statistic),
            "p": _finite(r.pvalue)}


def judge(test: dict, expect: str, alpha: float = ALPHA) -> str:
    """'reproduced', 'not reproduced' or 'inconclusive' for expect in greater, less, same, different."""
    p, t = test.get("p"), test.get("statistic")
    if p is None or t is None or math.isnan(p):
        return "inconclusive"
    if expect == "same":
        return "reproduced" if p >= alpha else "not reproduced"
    significant = p < alpha
    if expect == "different":
        return "reproduced" if significant else "not reproduced"
    sign_ok = t > 0 if expect == "greater" else t < 0
    return "reproduced" if significant and sign_ok else "not reproduced"


def combine(verdicts: list[str], mode: str = "all") -> str:
    if not verdicts:
        return "inconclusive"
    if mode == "any":
        return "reproduced" if "reproduced" in verdicts else (
            "inconclusive" if "inconclusive" in verdicts else "not reproduced")
    if all(v == "reproduced" for v in verdicts):
        return "reproduced"
    if "not reproduced" in verdicts:
        return "not reproduced"
    return "inconclusive"


def claim(cid: str, section: str, paper: str, expect: str, kind: str, a: tuple[str, list], b: tuple[str, list] | float,
          paper_check: tuple | None = None, alpha: float = ALPHA) -> dict:
    """One tested claim: kind is 'welch', 'paired' or 'one-sample'; a and b are (label, values) (b a number for
    one-sample); paper_check is (m1, s1, m2, s2) from the paper's tables, or None."""
    label_a, xa = a
    if kind == "one-sample":
        label_b, xb = "T", None
        test = one_sample(xa, float(b))
        desc_b = {"mean": float(b), "sd": None, "n": None}
    else:
        label_b, xb = b
        if kind == "paired":
            test = paired(xa, xb)
        else:
            test = welch(xa, xb)
        desc_b = describe(xb)
    record = {"id": cid, "section": section, "paper": paper, "expect": expect, **test,
              "a": {"label": label_a, **describe(xa)}, "b": {"label": label_b, **desc_b},
              "verdict": judge(test, expect, alpha), "alpha": alpha}
    if paper_check is not None:
        check = welch_from_stats(*paper_check)
        record["paper_check"] = {**check, "verdict": judge(check, expect, alpha)}
    return record


def composite(cid: str, section: str, paper: str, parts: list[dict], mode: str = "all") -> dict:
    verdict = combine([p["verdict"] for p in parts], mode)
    checks = [p["paper_check"]["verdict"] for p in parts if "paper_check" in p]
    record = {"id": cid, "section": section, "paper": paper, "parts": parts, "verdict": verdict,
              "rule": "every part" if mode == "all" else "at least one part"}
    if checks and len(checks) == len(parts):
        record["paper_check"] = {"verdict": combine(checks, mode)}
    return record


def missing(cid: str, section: str, paper: str, why: str) -> dict:
    return {"id": cid, "section": section, "paper": paper, "verdict": "inconclusive", "note": why}


# ---------------------------------------------------------------- per-trial values
def robots_of(result: dict) -> int:
    return len(result["spec"]["robot_ids"])


def shares(result: dict, window: str = "stable") -> dict[str, float]:
    summary = result[window] if window in result else result["windows"][window]
    percent = summary.get("state_percent", {})
    return {s: float(percent.get(s, 0.0)) for s in state_names(robots_of(result))}


def performance(result: dict, window: str = "stable") -> float | None:
    summary = result.get(window) or result.get("windows", {}).get(window)
    return None if summary is None else float(summary["performance_per_min"])


def by_trial(results: list[dict]) -> dict[int, dict]:
    return {r["spec"]["trial"]: r for r in results}


def _paired_values(xs: dict[int, dict], ys: dict[int, dict], fx, fy) -> tuple[list, list]:
    common = sorted(set(xs) & set(ys))
    a = [fx(xs[i]) for i in common]
    b = [fy(ys[i]) for i in common]
    keep = [k for k in range(len(common)) if a[k] is not None and b[k] is not None]
    return [a[k] for k in keep], [b[k] for k in keep]


# ---------------------------------------------------------------- tables
def state_table(groups: dict[str, list[dict]], robots: int) -> dict:
    names = state_names(robots)
    table = {"states": names, "T": equation5(robots)}
    for group, results in groups.items():
        rows = [shares(r) for r in results if robots_of(r) == robots]
        if not rows:
            continue
        table[GROUP_LABELS.get(group, group)] = {
            "mean": [describe([row[s] for row in rows])["mean"] for s in names],
            "sd": [describe([row[s] for row in rows])["sd"] for s in names],
            "n": len(rows)}
    return table


def performance_table(groups: dict[str, list[dict]]) -> dict:
    out = {}
    for group, results in groups.items():
        label = GROUP_LABELS.get(group, group)
        out[label] = {"stable": describe([performance(r) for r in results]),
                      "convergence": describe([performance(r, "convergence") for r in results]),
                      "early": describe([performance(r, "early") for r in results])}
        if group == "static" and results:
            out[label]["allocation"] = results[0].get("static_allocation")
    return out


# ---------------------------------------------------------------- the paper's claims
def _col(results: list[dict], state: str) -> list[float]:
    return [shares(r)[state] for r in results]


def _perf(results: list[dict], window: str = "stable") -> list[float]:
    return [v for v in (performance(r, window) for r in results) if v is not None]


def _paper_state(exp: str, group: str, state: str) -> tuple[float, float] | None:
    table = PAPER_TABLES.get(exp, {})
    if group not in table:
        return None
    h = int(state.split(":")[0])
    return table[group]["mean"][h], table[group]["sd"][h]


def _check(exp_a: str, group_a: str, state_a: str, exp_b: str, group_b: str, state_b: str) -> tuple | None:
    x, y = _paper_state(exp_a, group_a, state_a), _paper_state(exp_b, group_b, state_b)
    return None if x is None or y is None else (*x, *y)


def claims_for(name: str, data: dict[str, dict[str, list[dict]]], alpha: float = ALPHA) -> list[dict]:
    """Every claim the paper makes in the section of experiment `name`, tested on our trials.

    data: experiment -> group -> trial results (other experiments are needed for the cross-phase claims).
    """
    g = data.get(name, {})
    A, R, S = g.get("vc", []), g.get("random", []), g.get("static", [])
    out: list[dict] = []
    if not A:
        return out
    if name == "initial":
        sec = "6.1"
        out.append(claim("6.1-a", sec, "The increase in the amount of time spent in state 3:3 (A over R) is "
                         "statistically significant.", "greater", "welch", ("A 3:3 %", _col(A, "3:3")),
                         ("R 3:3 %", _col(R, "3:3")), _check("initial", "A", "3:3", "initial", "R", "3:3"), alpha))
        parts = [claim(f"6.1-b/{s}", sec, f"A: 3:3 above {s}", "greater", "paired", ("A 3:3 %", _col(A, "3:3")),
                       (f"A {s} %", _col(A, s)), _check("initial", "A", "3:3", "initial", "A", s), alpha)
                 for s in state_names(6) if s != "3:3"]
        out.append(composite("6.1-b", sec, "The time the adaptive group spends in state 3:3 is also significantly "
                             "higher than the time spent in any of the other states.", parts))
        out.append(claim("6.1-c", sec, "The performance of the VC group is significantly higher than the "
                         "performance of a group controlled by a random choice algorithm.", "greater", "welch",
                         ("A performance /min", _perf(A)), ("R performance /min", _perf(R)), None, alpha))
        t = equation5(6)
        parts = [claim(f"6.1-d/{s}", sec, f"R {s} differs from T", "different", "one-sample",
                       (f"R {s} %", _col(R, s)), t[h], None, alpha) for h, s in enumerate(state_names(6))]
        out.append(composite("6.1-d", sec, "The time distribution produced by the six random controllers is "
                             "closely aligned with the theoretical estimate (T), though the differences are "
                             "statistically significant.", parts, mode="any"))
    elif name in ("vacancy", "no-vacancy"):
        vac = name == "vacancy"
        sec = "6.2" if vac else "6.3"
        init = by_trial(data.get("initial", {}).get("vc", []))
        mine = by_trial(A)
        if vac:
            out.append(claim("6.2-a", sec, "The converged controllers kept the system in state 3:2 for a "
                             "significantly larger amount of time than a group of five random controllers.",
                             "greater", "welch", ("A 3:2 %", _col(A, "3:2")), ("R 3:2 %", _col(R, "3:2")),
                             _check("vacancy", "A", "3:2", "vacancy", "R", "3:2"), alpha))
            out.append(claim("6.2-b", sec, "The group has adapted its structure from one that promotes 3:3 to one "
                             "that promotes 3:2 (tested: A spends more time in 3:2 than in 2:3).", "greater",
                             "paired", ("A 3:2 %", _col(A, "3:2")), ("A 2:3 %", _col(A, "2:3")),
                             _check("vacancy", "A", "3:2", "vacancy", "A", "2:3"), alpha))
        else:
            other = data.get("vacancy", {}).get("vc", [])
            if other:
                parts = [claim(f"6.3-a/{s}", sec, f"{s}: no-vacancy A vs vacancy A", "same", "welch",
                               (f"A {s} % (6.3)", _col(A, s)), (f"A {s} % (6.2)", _col(other, s)),
                               _check("no-vacancy", "A", s, "vacancy", "A", s), alpha) for s in state_names(5)]
                out.append(composite("6.3-a", sec, "The time distribution during the stable period was not "
                                     "significantly different from the distribution produced when a vacancy was "
                                     "created (6.2).", parts))
            else:
                out.append(missing("6.3-a", sec, "Not significantly different from 6.2's distribution.",
                                   "needs the vacancy experiment's trials"))
        drop = ("On the removal of a robot from the high-value circuit, the performance drops sharply."
                if vac else "Performance fell significantly when the robot was removed.")
        if init:
            a, b = _paired_values(mine, init, lambda r: performance(r, "early"), lambda r: performance(r))
            out.append(claim(f"{sec}-drop", sec, drop + " (tested: the first window after the removal vs the "
                             "initial trial's stable period, trial by trial)", "less", "paired",
                             ("A early /min", a), ("initial A stable /min", b), None, alpha))
        else:
            out.append(missing(f"{sec}-drop", sec, drop, "needs the initial experiment's trials"))
        if vac:
            a, b = _paired_values(mine, mine, lambda r: performance(r), lambda r: performance(r, "early"))
            out.append(claim("6.2-rise", sec, "After the re-convergence period the performance rises again "
                             "(tested: stable period vs the first window after the removal).", "greater", "paired",
                             ("A stable /min", a), ("A early /min", b), None, alpha))
        out.append(claim(f"{sec}-random", sec, "The stable performance is significantly higher than the "
                         "performance of five random controllers.", "greater", "welch",
                         ("A stable /min", _perf(A)), ("R /min", _perf(R)), None, alpha))
        if vac:
            out.append(claim("6.2-static", sec, "The stable performance is significantly higher than the mean "
                             "performance of a group controlled by a static TA algorithm optimized for six robots "
                             "(3:3 less the removed robot: 2:3).", "greater", "welch",
                             ("A stable /min", _perf(A)), ("S 2:3 /min", _perf(S)), None, alpha))
        else:
            other = data.get("vacancy", {}).get("vc", [])
            if other:
                out.append(claim("6.3-vs-6.2", sec, "There was no significant difference in the performance during "
                                 "the stable period of this experiment and that of 6.2.", "same", "welch",
                                 ("A stable /min (6.3)", _perf(A)), ("A stable /min (6.2)", _perf(other)),
                                 None, alpha))
            else:
                out.append(missing("6.3-vs-6.2", sec, "No difference in stable performance vs 6.2.",
                                   "needs the vacancy experiment's trials"))
            a, b = _paired_values(mine, mine, lambda r: performance(r, "convergence"), lambda r: performance(r))
            out.append(claim("6.3-periods", sec, "There was no significant difference in performance between the "
                             "convergence and stable periods.", "same", "paired", ("A convergence /min", a),
                             ("A stable /min", b), None, alpha))
    elif name == "swap":
        sec = "6.4"
        vac = data.get("vacancy", {}).get("vc", [])
        if vac:
            parts = [claim(f"6.4-a/{s}", sec, f"{s}: swap A above vacancy A", "greater", "welch",
                           (f"A {s} % (6.4)", _col(A, s)), (f"A {s} % (6.2)", _col(vac, s)),
                           _check("swap", "A", s, "vacancy", "A", s), alpha) for s in ("3:2", "4:1")]
            out.append(composite("6.4-a", sec, "The stable time distribution had significantly higher values for "
                                 "states 3:2 and 4:1 than the one of 6.2 (h counts robots on the new high-value "
                                 "circuit).", parts))
        else:
            out.append(missing("6.4-a", sec, "3:2 and 4:1 higher than 6.2.", "needs the vacancy experiment"))
        out.append(claim("6.4-b", sec, "Compared to five random controllers, significantly higher time in 3:2.",
                         "greater", "welch", ("A 3:2 %", _col(A, "3:2")), ("R 3:2 %", _col(R, "3:2")),
                         _check("swap", "A", "3:2", "vacancy", "R", "3:2"), alpha))
        parts = [claim(f"6.4-c/{s}", sec, f"A {s} below R {s}", "less", "welch", (f"A {s} %", _col(A, s)),
                       (f"R {s} %", _col(R, s)), _check("swap", "A", s, "vacancy", "R", s), alpha)
                 for s in state_names(5) if s != "3:2"]
        out.append(composite("6.4-c", sec, "Compared to five random controllers, significantly lower values for "
                             "all other states.", parts))
        vac_by = by_trial(vac)
        mine = by_trial(A)
        if vac_by:
            a, b = _paired_values(mine, vac_by, lambda r: performance(r, "early"), lambda r: performance(r))
            out.append(claim("6.4-drop", sec, "When the task values were changed, the performance fell "
                             "significantly (tested: first window after the swap vs the source vacancy trial's "
                             "stable period).", "less", "paired", ("A early /min", a),
                             ("vacancy A stable /min", b), None, alpha))
            a, b = _paired_values(mine, vac_by, lambda r: performance(r), lambda r: performance(r))
            out.append(claim("6.4-back", sec, "After the re-convergence period the performance was back up to a "
                             "level not significantly different from the initial level (6.2's stable period).",
                             "same", "paired", ("A stable /min", a), ("vacancy A stable /min", b), None, alpha))
        else:
            out.append(missing("6.4-drop", sec, "Performance fell at the swap.", "needs the vacancy experiment"))
            out.append(missing("6.4-back", sec, "Performance recovered.", "needs the vacancy experiment"))
    return out


def paper_self_check() -> list[dict]:
    """The paper's claims tested on the paper's own Tables 1-4 (Welch from mean, sd, n = 20)."""
    rows = []
    for cid, text, expect, a, b in [
        ("6.1-a", "A 3:3 > R 3:3", "greater", ("initial", "A", "3:3"), ("initial", "R", "3:3")),
        ("6.2-a", "A 3:2 > R 3:2", "greater", ("vacancy", "A", "3:2"), ("vacancy", "R", "3:2")),
        ("6.4-a/3:2", "6.4 A 3:2 > 6.2 A 3:2", "greater", ("swap", "A", "3:2"), ("vacancy", "A", "3:2")),
        ("6.4-a/4:1", "6.4 A 4:1 > 6.2 A 4:1", "greater", ("swap", "A", "4:1"), ("vacancy", "A", "4:1")),
        ("6.4-b", "6.4 A 3:2 > R 3:2", "greater", ("swap", "A", "3:2"), ("vacancy", "R", "3:2")),
        *[(f"6.4-c/{s}", f"6.4 A {s} < R {s}", "less", ("swap", "A", s), ("vacancy", "R", s))
          for s in state_names(5) if s != "3:2"],
        *[(f"6.3-a/{s}", f"6.3 A {s} = 6.2 A {s}", "same", ("no-vacancy", "A", s), ("vacancy", "A", s))
          for s in state_names(5)],
    ]:
        check = welch_from_stats(*_paper_state(*a), *_paper_state(*b))
        rows.append({"id": cid, "comparison": text, "expect": expect, **check, "verdict": judge(check, expect)})
    return rows
