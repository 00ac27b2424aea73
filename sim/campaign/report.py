"""``asv campaign report DIR``: the autonomy campaign's figures, Markdown and plots.

    asv campaign report DIR

reads ``DIR/results.jsonl`` (:class:`sim.campaign.results.ResultsLog`: one record per
mission, the latest line of each id, bad lines skipped and named) and writes into
``DIR/report/``, every file atomically:

``summary.json``
    :func:`summarize` (plus ``results_lines_skipped``), the keys ``bench/campaign.py``
    reports.
``report.md``
    a table per scenario set, the paper's reference figures beside this campaign's, every
    failure with its reasons, a link to its track picture and to its mission report (where
    ``report_dir/report.md`` exists), and the plots.
``success.png``, ``interventions.png``, ``regret.png``
    bar charts of the completed and success rates and of the interventions per mission per
    scenario set (the paper's figures as dashed lines), and a histogram of the regret.
``tracks/<mission_id>.png``
    each failure's track picture, copied from its record's ``track_png`` (pictures of
    missions that are no longer failures are removed).
``tracks/<mission_id>.closeup.png``
    each failure's close-up (:mod:`sim.campaign.closeup`: the true rocks, logs, weeds and
    shore 40 m round where it failed, the track coloured by time, the hull at each
    collision), drawn where its mission folder keeps ``scenario.toml`` and the run's
    ``track.csv``; report.md links it beside the track picture.

An optional ``DIR/explanations.toml`` explains failures (issue 25: every failure fixed or
explained in the report): a table ``[explanations]`` of mission id -> text (Markdown),
printed under that failure; ``summary.json`` counts ``failures`` and
``failures_explained``, and report.md names the failures still unexplained. A file that is
not TOML, or whose ``[explanations]`` holds anything but strings, is refused (exit 2)
naming the file and the key.

Each finished record's ``success`` is judged again by its scenario set's current rule
(:func:`rescore`) where its mission's ``mission.json`` is kept, so a rule fixed after the
missions ran applies to them.

Figures (:func:`summarize`; over the *finished* records, errors counted apart):

* ``missions``: finished records; ``errors``: records of status error.
* ``completed_rate``: completed / missions; ``success_rate`` (per set): the scenario set's
  own success rule / missions; ``rock_garden_success``: the success rate of set
  ``rock-garden``; None where there is no finished mission.
* ``interventions_per_mission``: interventions / missions (an intervention: stalled with no
  progress for the configured time, an operator command, the wall-clock cap);
  ``collisions``: the total.
* ``edge_decisions_correct_rate``: correct / (correct + wrong) stochastic-edge decisions
  (``A``, never attempted, counts neither); None without any decision.
* ``regret``: ``distance_m / optimum_m - 1`` (dimensionless; 0.1 = 10 % longer than the
  clairvoyant tour of the drawn world) of the *completed* missions that sampled every target
  reachable in the drawn world, with ``optimum_m > 0`` (an unfinished tour's distance, or
  a tour home with targets given up, is not comparable with the whole tour's optimum):
  ``median``, ``p90`` (linear interpolation between order statistics, numpy's default),
  ``n``; None figures without any.

A **failure** is a record that errored, did not complete (unless a hard case's early verdict
ended it: ``stopped`` "verdict: ..."), had a collision, needed an intervention, or did not
meet its scenario set's success rule (with the verdict, if any); report.md lists each with
every reason that applies.

Exit status: 0 when written (the paths are printed); 2, with one line on stderr, for a
missing ``DIR``, one without ``results.jsonl``, or one whose file holds no valid record.

Source: issue 25 (``asv campaign report DIR``: Markdown and plots, success and
interventions per scenario set, regret histogram, a track picture of every failure; the
bench's keys); Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation
Using Satellite Images", ICRA 2023, the section on its field results: 2 interventions in 7
field runs, and the local planner through the rock garden 7 times of 10 (0.70), the
figures this report sets beside the campaign's.
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from common.cli import parse_or_usage
from common.fileio import atomic_write_bytes, atomic_write_json, atomic_write_text
from common.plotting import pyplot, save_png
from sim.campaign import hardcases
from sim.campaign.closeup import write_closeup
from sim.campaign.hardcases import ROCK_GARDEN, VERDICT
from sim.campaign.results import RESULTS_FILE, MissionRecord, ResultsLog

PROG = "asv campaign report"
USAGE = f"usage: {PROG} DIR (see {PROG} -h)"
REPORT_DIR = "report"
REPORT_MD, SUMMARY_JSON = "report.md", "summary.json"
SUCCESS_PNG, INTERVENTIONS_PNG, REGRET_PNG = "success.png", "interventions.png", "regret.png"
TRACKS_DIR = "tracks"
CLOSEUP_SUFFIX = ".closeup.png"
"""A failure's close-up (:mod:`sim.campaign.closeup`) beside its track picture."""
MISSION_REPORT_MD = "report.md"
"""A mission's own report in its ``report_dir`` (services/executor/report.py)."""
DPI = 110

PAPER = {
    "field_runs": 7,
    "field_interventions": 2,
    "interventions_per_mission": 2 / 7,
    "rock_garden_runs": 10,
    "rock_garden_passed": 7,
    "rock_garden_success": 0.70,
}
"""The paper's field figures: 2 interventions in 7 runs; the local planner through the rock
garden 7 times of 10 (3 trapped or collided)."""
ROCK_GARDEN_TARGET = 0.95
"""Issue 25's target for ``rock_garden_success``."""
KEPT_UP_MAX = 0.05
"""A mission kept up with its time scale when no service's main loop overran its period in
more than this fraction of its iterations (the record's ``loop_overruns``)."""


class Refused(Exception):
    """A campaign folder that cannot be reported; the message is the one stderr line."""


# --------------------------------------------------------------------------- figures


def _rate(num: float, den: float) -> float | None:
    return None if den == 0 else num / den


def regrets(records: Sequence[MissionRecord]) -> list[float]:
    """``distance_m / optimum_m - 1`` of the finished, completed records that sampled
    every reachable target, with ``optimum_m > 0``, in record order."""
    return [
        r.distance_m / r.optimum_m - 1.0
        for r in records
        if r.status == "finished"
        and r.completed
        and r.targets_sampled >= r.targets_reachable
        and r.optimum_m > 0
    ]


def _regret_stats(values: Sequence[float]) -> dict[str, Any]:
    if not values:
        return {"median": None, "p90": None, "n": 0}
    a = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "n": len(values),
    }


def _figures(records: Sequence[MissionRecord]) -> dict[str, Any]:
    fin = [r for r in records if r.status == "finished"]
    n = len(fin)
    correct = sum(r.edge_decisions_correct for r in fin)
    wrong = sum(r.edge_decisions_wrong for r in fin)
    return {
        "missions": n,
        "errors": sum(r.status == "error" for r in records),
        "completed_rate": _rate(sum(r.completed for r in fin), n),
        "success_rate": _rate(sum(r.success for r in fin), n),
        "interventions": sum(r.interventions for r in fin),
        "interventions_per_mission": _rate(sum(r.interventions for r in fin), n),
        "collisions": sum(r.collisions for r in fin),
        "edge_decisions_correct": correct,
        "edge_decisions_wrong": wrong,
        "edge_decisions_correct_rate": _rate(correct, correct + wrong),
        "regret": _regret_stats(regrets(fin)),
    }


def keeping_up(records: Sequence[MissionRecord]) -> dict[str, Any]:
    """Whether the machine kept up, over the finished records that measured it
    (``loop_overruns``): ``measured`` (how many), ``time_scales`` (the distinct ones),
    ``behind`` (mission ids whose busiest loop overran more than :data:`KEPT_UP_MAX`),
    ``worst``: {``mission_id``, ``service``, ``rate``} of the highest rate (None: none)."""
    fin = [r for r in records if r.status == "finished" and r.loop_overruns is not None]
    worst: dict[str, Any] | None = None
    behind = []
    for r in fin:
        busiest = max((r.loop_overruns or {}).items(), key=lambda kv: kv[1], default=None)
        if busiest is None:
            continue
        if busiest[1] > KEPT_UP_MAX:
            behind.append(r.mission_id)
        if worst is None or busiest[1] > worst["rate"]:
            worst = {"mission_id": r.mission_id, "service": busiest[0], "rate": busiest[1]}
    scales = sorted({r.time_scale for r in fin if r.time_scale is not None})
    return {"measured": len(fin), "time_scales": scales, "behind": behind, "worst": worst}


def summarize(records: Sequence[MissionRecord]) -> dict[str, Any]:
    """The campaign's figures (module docstring) of ``records`` (one per mission, as
    :meth:`ResultsLog.records` gives them). The bench's keys ``missions``,
    ``completed_rate``, ``interventions_per_mission``, ``collisions``,
    ``rock_garden_success`` and ``edge_decisions_correct_rate`` at the top, with ``errors``,
    ``success_rate``, ``regret`` and the counts behind the rates; ``intervention_reasons``
    (reason -> count over the finished missions); ``scenario_sets``: name -> ``missions``,
    ``completed_rate``, ``success_rate``, ``interventions_per_mission``, ``collisions``,
    ``regret`` {median, p90, n}, ``errors`` (and the same counts); ``paper``: the paper's
    reference figures."""
    out = _figures(records)
    rg = [r for r in records if r.scenario_set == ROCK_GARDEN and r.status == "finished"]
    out["rock_garden_success"] = _rate(sum(r.success for r in rg), len(rg))
    out["rock_garden_missions"] = len(rg)
    reasons: Counter[str] = Counter()
    for r in records:
        if r.status == "finished":
            reasons.update(r.intervention_reasons)
    out["intervention_reasons"] = dict(sorted(reasons.items()))
    out["keeping_up"] = keeping_up(records)
    names = sorted({r.scenario_set for r in records})
    out["scenario_sets"] = {s: _figures([r for r in records if r.scenario_set == s]) for s in names}
    out["paper"] = dict(PAPER)
    return out


def failure_reasons(r: MissionRecord) -> list[str]:
    """Why ``r`` is a failure ([] when it is not): its error; not completed; collisions;
    interventions (with their reasons); the scenario set's success rule not met."""
    if r.status == "error":
        return [f"error: {r.error}"]
    out = []
    verdict = (r.stopped or "").startswith(VERDICT)
    if not r.completed and not verdict:  # a hard case's verdict ends its run by design
        out.append(f"not completed ({r.targets_sampled}/{r.targets_reachable} targets sampled)")
    if r.collisions:
        out.append(f"{r.collisions} collision{'s' if r.collisions != 1 else ''}")
    if r.interventions:
        why = "; ".join(r.intervention_reasons) or "reason not recorded"
        out.append(f"{r.interventions} intervention{'s' if r.interventions != 1 else ''}: {why}")
    if not r.success:
        why = f" ({r.stopped})" if verdict else ""
        out.append(f"the {r.scenario_set} success rule not met{why}")
    return out


# --------------------------------------------------------------------------- markdown


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else format(x, fmt)


def _row(name: str, f: dict[str, Any]) -> str:
    g = f["regret"]
    return (
        f"| {name} | {f['missions']} | {_f(f['completed_rate'])} | {_f(f['success_rate'])} | "
        f"{_f(f['interventions_per_mission'])} | {f['collisions']} | "
        f"{_f(g['median'], '.3f')} | {_f(g['p90'], '.3f')} | {f['errors']} |"
    )


def _track_names(ids: Sequence[str]) -> dict[str, str]:
    """A file name per mission id for its copied track picture (unsafe characters as
    ``_``; a clash gets ``-2``, ``-3``, ...)."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for mid in ids:
        base = re.sub(r"[^A-Za-z0-9._-]", "_", mid).lstrip(".") or "mission"
        name, k = base, 1
        while name in used:
            k += 1
            name = f"{base}-{k}"
        used.add(name)
        out[mid] = f"{name}.png"
    return out


def markdown(
    summary: dict[str, Any],
    failures: Sequence[tuple[MissionRecord, list[str], str | None, str | None, str | None]],
    skipped: Sequence[tuple[int, str]] = (),
    explained: dict[str, str] | None = None,
) -> str:
    """report.md's text: ``failures`` as ``(record, reasons, track picture, mission
    report, close-up)``, the paths relative to the report folder (None: there is none);
    ``explained``: mission id -> explanation (:func:`load_explanations`)."""
    explained = explained or {}
    s = summary
    p = s["paper"]
    lines = [
        "# Autonomy campaign",
        "",
        f"{s['missions']} mission(s) finished, {s['errors']} error(s) "
        f"(records of `{RESULTS_FILE}`, the latest per mission).",
        "",
    ]
    if skipped:
        lines += [
            f"{len(skipped)} line(s) of `{RESULTS_FILE}` skipped: "
            + "; ".join(f"line {i}: {why}" for i, why in skipped[:10])
            + (" ..." if len(skipped) > 10 else ""),
            "",
        ]
    lines += [
        "## Per scenario set",
        "",
        "Rates over the finished missions; regret = distance / optimum − 1 over the completed "
        "ones.",
        "",
        "| scenario set | missions | completed | success | interventions / mission | "
        "collisions | regret median | regret p90 | errors |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        *(_row(name, f) for name, f in s["scenario_sets"].items()),
        _row("**all**", s),
        "",
        "## Against the paper",
        "",
        "| figure | paper (field) | this campaign (simulated) |",
        "|---|---|---|",
        f"| interventions per mission | {p['field_interventions']} in {p['field_runs']} runs "
        f"({p['interventions_per_mission']:.2f}) | {_f(s['interventions_per_mission'])} "
        f"({s['interventions']} in {s['missions']}) |",
        f"| rock garden success | {p['rock_garden_passed']} of {p['rock_garden_runs']} "
        f"({p['rock_garden_success']:.2f}) | {_f(s['rock_garden_success'])} "
        f"({s['rock_garden_missions']} runs; target ≥ {ROCK_GARDEN_TARGET:.2f}) |",
        "",
        "## Bench keys",
        "",
        *(
            f"- `{k}`: {_f(s[k]) if isinstance(s[k], float) or s[k] is None else s[k]}"
            for k in (
                "missions",
                "completed_rate",
                "interventions_per_mission",
                "collisions",
                "rock_garden_success",
                "edge_decisions_correct_rate",
            )
        ),
        "",
    ]
    if s["intervention_reasons"]:
        lines += [
            "Intervention reasons: "
            + ", ".join(f"{why} ({n})" for why, n in s["intervention_reasons"].items()),
            "",
        ]
    lines += _keeping_up_lines(s["keeping_up"])
    unexplained = [r.mission_id for r, *_ in failures if r.mission_id not in explained]
    lines += [f"## Failures ({len(failures)})", ""]
    if failures:
        lines += [
            f"{len(failures) - len(unexplained)} explained (`{EXPLANATIONS_FILE}`); "
            + (f"not yet: {', '.join(f'`{i}`' for i in unexplained)}" if unexplained else
               "none unexplained") + ".",
            "",
        ]  # fmt: skip
    else:
        lines.append("none")
    for r, reasons, png, mission_md, close in failures:
        links = [f"[track]({png})" if png else "no track picture"]
        if close:
            links.append(f"[close-up]({close})")
        if mission_md:
            links.append(f"[mission report]({mission_md})")
        lines.append(
            f"- `{r.mission_id}` ({r.scenario_set}, seed {r.seed}): "
            f"{'; '.join(reasons)} — {' · '.join(links)}"
        )
        if r.mission_id in explained:
            lines.append(f"  - *Explained:* {explained[r.mission_id]}")
    lines += [
        "",
        "## Plots",
        "",
        f"![completed and success rate per scenario set]({SUCCESS_PNG})",
        "",
        f"![interventions per mission per scenario set]({INTERVENTIONS_PNG})",
        "",
        f"![regret histogram]({REGRET_PNG})",
        "",
    ]
    return "\n".join(lines)


def _keeping_up_lines(k: dict[str, Any]) -> list[str]:
    """The report's "Keeping up" paragraph (nothing when no record measured it)."""
    if not k["measured"]:
        return []
    scales = ", ".join(f"{x:g}x" for x in k["time_scales"]) or "unrecorded"
    w = k["worst"]
    worst = (
        f"the busiest loop: {w['service']} in `{w['mission_id']}`, {100 * w['rate']:.1f} % of "
        "its iterations overran"
        if w
        else "no loop measured"
    )
    behind = (
        f"behind (> {100 * KEPT_UP_MAX:g} % overruns): " + ", ".join(f"`{i}`" for i in k["behind"])
        if k["behind"]
        else f"none behind (> {100 * KEPT_UP_MAX:g} % overruns)"
    )
    return [
        "## Keeping up",
        "",
        f"{k['measured']} mission(s) measured their services' main loops (time scale "
        f"{scales}); {worst}; {behind}.",
        "",
    ]


# --------------------------------------------------------------------------- plots


def _save(fig: Any, path: Path) -> Path:
    return save_png(fig, path, DPI)


def _none0(x: float | None) -> float:
    return 0.0 if x is None else x


def _bars_figure(n: int) -> tuple[Any, Any, np.ndarray]:
    """A figure for ``n`` groups of bars, wide enough for their labels; (fig, ax, x)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(6.5, 1.3 * n + 2), 4.2), dpi=DPI, layout="constrained")
    return fig, ax, np.arange(n)


def plot_success(summary: dict[str, Any], path: Path) -> Path:
    """Bars of the completed and success rates per scenario set, the paper's rock-garden
    0.70 and the target 0.95 dashed."""
    sets = summary["scenario_sets"]
    names = list(sets)
    fig, ax, x = _bars_figure(len(names))
    w = 0.38
    ax.bar(x - w / 2, [_none0(sets[n]["completed_rate"]) for n in names], w, label="completed")
    ax.bar(x + w / 2, [_none0(sets[n]["success_rate"]) for n in names], w, label="success")
    ax.axhline(
        PAPER["rock_garden_success"],
        ls="--",
        color="#d62728",
        lw=1,
        label="paper: rock garden 0.70",
    )
    ax.axhline(ROCK_GARDEN_TARGET, ls=":", color="#2ca02c", lw=1, label="target 0.95")
    ax.set_xticks(x, [f"{n}\n({sets[n]['missions']})" for n in names])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate over finished missions")
    ax.set_title("Completed and success rate per scenario set (finished missions)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=4, frameon=False)
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    return _save(fig, path)


def plot_interventions(summary: dict[str, Any], path: Path) -> Path:
    """Bars of the interventions per mission per scenario set, the paper's 2/7 dashed."""
    sets = summary["scenario_sets"]
    names = list(sets)
    fig, ax, x = _bars_figure(len(names))
    ax.bar(x, [_none0(sets[n]["interventions_per_mission"]) for n in names], 0.6, color="#ff7f0e")
    ax.axhline(
        PAPER["interventions_per_mission"],
        ls="--",
        color="#d62728",
        lw=1,
        label="paper: 2 in 7 field runs",
    )
    ax.set_xticks(x, [f"{n}\n({sets[n]['missions']})" for n in names])
    ax.set_ylabel("interventions per mission")
    ax.set_title("Interventions per mission per scenario set (finished missions)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    return _save(fig, path)


def plot_regret(records: Sequence[MissionRecord], path: Path) -> Path:
    """A histogram of the regret (stacked by scenario set)."""
    plt = pyplot()
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=DPI, layout="constrained")
    names = sorted({r.scenario_set for r in records})
    data = [regrets([r for r in records if r.scenario_set == n]) for n in names]
    kept = [(n, d) for n, d in zip(names, data, strict=True) if d]
    if kept:
        ax.hist([d for _, d in kept], bins=20, stacked=True, label=[n for n, _ in kept])
        ax.legend(fontsize=8)
    else:
        ax.text(
            0.5,
            0.5,
            "no completed mission with an optimum",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
    ax.set_xlabel("regret: distance / optimum − 1")
    ax.set_ylabel("missions")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("Regret of the completed missions")
    ax.grid(True, lw=0.3, alpha=0.5)
    return _save(fig, path)


# --------------------------------------------------------------------------- writing


EXPLANATIONS_FILE = "explanations.toml"


def load_explanations(dir: str | Path) -> dict[str, str]:
    """``DIR/explanations.toml``'s ``[explanations]`` (mission id -> text); {} without the
    file. Refused (module docstring) when it is malformed."""
    path = Path(dir) / EXPLANATIONS_FILE
    if not path.is_file():
        return {}
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise Refused(f"{path}: not a TOML file: {e}") from e
    table = doc.get("explanations", {})
    if not isinstance(table, dict):
        raise Refused(f"{path}: [explanations] must be a table of mission id = text")
    for k, v in table.items():
        if not isinstance(v, str) or not v.strip():
            raise Refused(f"{path}: explanations.{k} must be a non-empty string")
    return {str(k): v.strip() for k, v in table.items()}


def rescore(dir: str | Path, records: Sequence[MissionRecord]) -> list[MissionRecord]:
    """``records`` with ``success`` judged again by the scenario set's current rule
    (:func:`sim.campaign.hardcases.success`) wherever the mission's spec
    (``DIR/missions/<id>/mission.json``) is still there: a rule fixed after missions ran
    applies to them (the runs themselves are not repeated); others as recorded."""
    from sim.campaign.world import load_mission

    out = []
    for r in records:
        finished = r.status == "finished"
        spec = load_mission(Path(dir) / "missions" / r.mission_id) if finished else None
        if spec is not None:
            r = replace(r, success=bool(hardcases.success(spec, asdict(r))))
        out.append(r)
    return out


def write_report(
    dir: str | Path,
    records: Sequence[MissionRecord],
    skipped: Sequence[tuple[int, str]] = (),
) -> dict[str, Path]:
    """Write ``dir/report/`` (module docstring) of ``records``, each file atomically;
    ``skipped``: the bad lines of the results file, named in report.md and summary.json.
    Returns the paths by name: ``md``, ``summary``, ``success``, ``interventions``,
    ``regret`` and ``track:<mission_id>`` per copied track picture. A failure whose
    ``track_png`` is None or missing is listed without a picture."""
    root = Path(dir)
    out_dir = root / REPORT_DIR
    tracks = out_dir / TRACKS_DIR
    explained = load_explanations(root)
    records = rescore(root, records)
    summary = summarize(records)
    summary["results_lines_skipped"] = [[i, why] for i, why in skipped]
    fails = [(r, why) for r in records if (why := failure_reasons(r))]
    summary["failures"] = len(fails)
    summary["failures_explained"] = sum(r.mission_id in explained for r, _ in fails)
    names = _track_names([r.mission_id for r, _ in fails])
    written: dict[str, Path] = {}
    failures: list[tuple[MissionRecord, list[str], str | None, str | None, str | None]] = []
    for r, why in fails:
        rel = None
        src = root / r.track_png if r.track_png else None
        if src is not None and src.is_file():
            dst = atomic_write_bytes(tracks / names[r.mission_id], src.read_bytes())
            written[f"track:{r.mission_id}"] = dst
            rel = f"{TRACKS_DIR}/{dst.name}"
        md = root / r.report_dir / MISSION_REPORT_MD if r.report_dir else None
        md_rel = f"../{Path(r.report_dir).as_posix()}/{MISSION_REPORT_MD}"
        close_rel = None
        if r.report_dir:  # the mission folder holds the run folder (runner.run_one)
            name = Path(names[r.mission_id]).stem + CLOSEUP_SUFFIX
            main_why = next((w for w in why if not w.startswith("not completed")), why[0])
            title = f"{r.mission_id}: {main_why}"
            close = write_closeup(root / Path(r.report_dir).parent, why, tracks / name, title)
            if close is not None:
                written[f"closeup:{r.mission_id}"] = close
                close_rel = f"{TRACKS_DIR}/{name}"
        failures.append(
            (r, why, rel, md_rel if md is not None and md.is_file() else None, close_rel)
        )
    if tracks.is_dir():  # pictures of missions that are no longer failures
        keep = {p.name for k, p in written.items() if k.startswith(("track:", "closeup:"))}
        for old in tracks.glob("*.png"):
            if old.name not in keep and old.is_file() and not old.is_symlink():
                old.unlink()
    written["summary"] = atomic_write_json(out_dir / SUMMARY_JSON, summary)
    written["success"] = plot_success(summary, out_dir / SUCCESS_PNG)
    written["interventions"] = plot_interventions(summary, out_dir / INTERVENTIONS_PNG)
    written["regret"] = plot_regret(records, out_dir / REGRET_PNG)
    written["md"] = atomic_write_text(
        out_dir / REPORT_MD, markdown(summary, failures, skipped, explained)
    )
    return written


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("dir", type=Path, help=f"the campaign folder (holding {RESULTS_FILE})")
    return ap


def _load(root: Path) -> tuple[list[MissionRecord], list[tuple[int, str]]]:
    if not root.exists():
        raise Refused(f"{root}: no such folder")
    if not root.is_dir():
        raise Refused(f"{root}: not a folder")
    results = ResultsLog(root)
    if not results.path.is_file():
        raise Refused(f"{root}: no {RESULTS_FILE} (not a campaign folder, or nothing finished)")
    records = results.records()
    if not records:
        bad = f" ({len(results.skipped)} bad line(s))" if results.skipped else ""
        raise Refused(f"{results.path}: no mission record{bad}")
    return records, results.skipped


def main(argv: Sequence[str] | None = None) -> int:
    """``asv campaign report DIR`` (``argv`` the arguments after ``report``); returns the
    exit status (module docstring)."""
    args = parse_or_usage(_parser(), argv, USAGE)
    if args is None:
        return 2
    try:
        records, skipped = _load(args.dir)
        written = write_report(args.dir, records, skipped)
    except Refused as e:
        print(f"{PROG}: refused: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{PROG}: cannot write the report: {e}", file=sys.stderr)
        return 2
    if skipped:
        print(f"{PROG}: skipped {len(skipped)} bad line(s) of {RESULTS_FILE}", file=sys.stderr)
    n_tracks = sum(k.startswith("track:") for k in written)
    n_fail = report_failures(rescore(args.dir, records))
    print(
        f"{written['md']}: {sum(r.status == 'finished' for r in records)} finished, "
        f"{sum(r.status == 'error' for r in records)} error(s), {n_fail} failure(s); "
        f"{SUMMARY_JSON}, {SUCCESS_PNG}, {INTERVENTIONS_PNG}, {REGRET_PNG} and "
        f"{n_tracks} track picture(s) in {written['md'].parent}"
    )
    return 0


def report_failures(records: Sequence[MissionRecord]) -> int:
    """How many of ``records`` are failures (:func:`failure_reasons`)."""
    return sum(bool(failure_reasons(r)) for r in records)


if __name__ == "__main__":
    sys.exit(main())
