"""The demo's one-page report: a list of blocks rendered as Markdown and as HTML.

:func:`build_report` turns the demo summary (``DemoResult.to_dict()``) into blocks;
:func:`render_markdown` and :func:`render_html` write them.  Links are relative
to the demo folder, and only files that exist are linked.
"""

from __future__ import annotations

import functools
import html
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["Block", "build_report", "render_html", "render_markdown"]

#: A block: ("h1"|"h2"|"p"|"code", text), ("list", items), ("table", header, rows),
#: ("img", alt, path).
Block = tuple[Any, ...]


def _num(x: Any, fmt: str = ".4g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(x, fmt) if isinstance(x, int | float) else str(x)


class _Links:
    """Relative links to files inside the demo folder (only files that exist)."""

    def __init__(self, out: Path) -> None:
        self.out = out.resolve()

    def rel(self, path: str | Path) -> str | None:
        p = Path(path)
        p = p if p.is_absolute() else Path.cwd() / p
        try:
            rel = p.resolve().relative_to(self.out)
        except ValueError:
            return None
        return rel.as_posix() if (self.out / rel).is_file() else None

    def link(self, path: str | Path, text: str | None = None) -> str:
        rel = self.rel(path)
        if rel is None:
            return f"{text or Path(path).name} (missing)"
        return f"[{text or rel}]({rel})"

    def image(self, path: str | Path, alt: str) -> list[Block]:
        rel = self.rel(path)
        return [] if rel is None else [("img", alt, rel)]


def _steps_table(steps: Sequence[dict[str, Any]], links: _Links) -> Block:
    rows = [[s["name"], s["status"], f"{s['seconds']:.1f} s", f"`{s['command']}`",
             links.link(links.out / s["log"], "log") if s["log"] else ""] for s in steps]
    return ("table", ["step", "status", "time", "command", "output"], rows)


def _plan(r: dict[str, Any], links: _Links) -> list[Block]:
    segs = ", ".join(f"{s['mode']} {s['length']:.3f}" for s in r["segments"])
    return [("p", f"Word **{r['word']}**, length {r['length']:.4f} R_min, duration "
                  f"{r['duration']:.2f} s (segments: {segs})."),
            *links.image(r.get("plot", ""), "planned path")]


def _verify(r: dict[str, Any], out: Path, links: _Links) -> list[Block]:
    ok, free = r.get("planner_optimal", {}), r.get("free_cases", 0)
    blocks: list[Block] = [("p", f"Planner optimal in {ok.get('prescribed', 0)} of "
                                 f"{r['cases']} prescribed and {ok.get('free', 0)} of {free} "
                                 "free-heading cases; restricted problems agree with the "
                                 f"closed forms to {_num(r['restricted_max_rel_err'], '.2e')} "
                                 f"(max relative error), {len(r.get('solve_failures', []))} "
                                 f"solve failures; {r['seconds']:.0f} s.")]
    claims = r.get("unrestricted_not_optimal", []) + r.get("free_heading_not_optimal", [])
    if claims:
        rows = [[_num(c["alpha"], ".4f"), _num(c.get("beta"), ".4f"), _num(c["d"], "g"),
                 c["closed_word"], _num(c["closed_length"], ".4f"), c["best_sequence"],
                 _num(c["best_length"], ".4f")] for c in claims]
        blocks += [("p", "Cases where the paper's closed-form choice (RS+R / RS-R, or the "
                         "best two-segment word) is not the global optimum of the three-mode "
                         "robot (each re-checked by integration; the planner returns the "
                         "better sequence):"),
                   ("table", ["α", "β", "d", "paper's word", "length", "better sequence",
                              "length"], rows)]
    else:
        blocks.append(("p", "No case where the paper's closed-form choice is beaten."))
    blocks.append(("p", "Files: " + ", ".join(links.link(out / "verify" / f) for f in
                                             ("report.md", "report.json", "gap_map.png"))))
    return blocks + links.image(out / "verify" / "gap_map.png", "verification gap map")


def _rates_table(studies: Sequence[dict[str, Any]]) -> Block:
    conditions = [(r["noise"], r["amplitude"]) for r in studies[0]["rates"]]
    rows = []
    for k, (noise, amp) in enumerate(conditions):
        cells = [f"{noise} {amp:g}"]
        for s in studies:
            r = s["rates"][k]
            cells.append(f"{r['reach_rate']:.3f} [{r['ci'][0]:.3f}, {r['ci'][1]:.3f}]")
        rows.append(cells)
    return ("table", ["noise", *[f"{s['layout']} (reach, 95% CI)" for s in studies]], rows)


def _stability(r: dict[str, Any], links: _Links) -> list[Block]:
    studies = r.get("studies", [r])
    a = studies[0]["assumptions"]
    blocks: list[Block] = [
        ("p", f"Start {a['start']}, goal {a['goal']}, goal radius {a['goal_radius']} R_min, "
              f"time limit {a['time_limit']:.0f} s, Δt {a['sample_time']:.4f} s, "
              f"{a['integrator']} step, {studies[0]['rates'][0]['runs']} runs per condition; "
              f"{a['noise_model']}."),
        _rates_table(studies)]
    shown = [f for f in r.get("files", []) if Path(f).name == "fig9c.png"][:1]
    shown += [f for f in r.get("files", []) if Path(f).name.startswith("fig8_")][:1]
    for f in shown:
        blocks += links.image(f, Path(f).stem)
    return [*blocks, ("p", "Files: " + ", ".join(links.link(f) for f in r.get("files", [])))]


def _tune(r: dict[str, Any], links: _Links) -> list[Block]:
    p = r["parameters"]
    params = ", ".join(f"{k} {_num(v)}" for k, v in p.items())
    names = [k for k in r["table"][0] if isinstance(r["table"][0][k], dict)]
    rows = [[row["case"], *[f"{row[n]['reach_rate']:.3f}" for n in names]]
            for row in r["table"]]
    blocks: list[Block] = [
        ("p", f"Tuned: {params}. {r['evaluations']} evaluations in {r['tuning_seconds']:.0f} s. "
              f"Controller file {links.link(r['controller'])} ({r['content_hash']})."),
        ("p", "Held-out reach rates (noise conditions, robustness cases, then the "
              "four quadrant starts):"),
        ("table", ["case", *names], rows)]
    for f in r.get("files", []):
        if Path(f).name == "before_after.png":
            blocks += links.image(f, "before and after tuning")
    return [*blocks, ("p", "Files: " + ", ".join(links.link(f) for f in r.get("files", [])))]


def _export(r: dict[str, Any], out: Path, links: _Links, note: str) -> list[Block]:
    lo, hi = r["reach_rate_ci"]
    return [("p", f"{note}. `simulate` with it: reach rate {r['reach_rate']:.3f} "
                  f"[{lo:.3f}, {hi:.3f}] over {r['runs']} runs (layout {r['layout']}, goal "
                  f"radius {r['goal_radius']:g} R_min, time limit {r['time_limit']:.0f} s)."),
            *links.image(out / "export" / "closed_loop.png", "closed loop with the tuned file")]


def _twin(results: Sequence[dict[str, Any]], folder: Path, links: _Links) -> list[Block]:
    """Twin rows: one per step, the frame logs and plot found in ``folder``."""
    rows = []
    images: list[Block] = []
    for s in results:
        r = s["result"]
        if r is None:
            rows.append([s["name"], s["status"], "", "", "", "", ""])
            continue
        logs = sorted(folder.glob(f"{r['scenario']}_*.csv"))
        rows.append([r["scenario"], "reached" if r["reached"] else "NOT reached",
                     f"{r['time']:.1f} s", str(r["frames"]),
                     _num(r["max_tracking_error_mm"], ".3g"),
                     "OFF" if r.get("output_off") else "ON (!)",
                     ", ".join(links.link(p, p.name) for p in logs)])
        images += links.image(r.get("plot", folder / f"{r['scenario']}.png"),
                              f"twin {r['scenario']}")
    return [("table", ["scenario", "result", "time", "frames", "max tracking error (mm)",
                       "output after", "frame logs (CSV)"], rows), *images]


#: The lab's steps, in the demo's order.
LAB_STEPS = ("lab-robot", "lab-sweep", "lab-identify", "lab-tune", "lab-compare", "lab-twin")

#: Modes of the identified-vs-true table, in its order.
_LAB_MODES = ("S+", "S-", "R")


def _ci(value: Any, ci: Sequence[Any], fmt: str) -> str:
    return f"{_num(value, fmt)} [{_num(ci[0], fmt)}, {_num(ci[1], fmt)}]"


def _true_motion(robot: Any, hz: float) -> tuple[float, float]:
    """The true robot's speed (mm/s) and yaw rate (rad/s) at ``hz`` (0, 0 if still)."""
    motion = robot.motion_at(hz)
    return (0.0, 0.0) if motion is None else (motion.u1 * robot.rmin_mm, motion.u2)


def _lab_modes(r: dict[str, Any], robot: Any) -> Block:
    rows = []
    for name in _LAB_MODES:
        m = r["modes"][name]
        speed, yaw = _true_motion(robot, m["frequency_hz"])
        rows.append([name, _num(m["frequency_hz"], "g"),
                     _ci(m["speed_mm_s"], m["speed_mm_s_ci"], ".2f"), _num(speed, ".2f"),
                     _ci(m["yaw_rate_rad_s"], m["yaw_rate_rad_s_ci"], ".3f"), _num(yaw, ".3f")])
    return ("table", ["mode", "chosen frequency (Hz)", "speed identified [95 % CI] (mm/s)",
                      "speed true (mm/s)", "yaw rate identified [95 % CI] (rad/s)",
                      "yaw rate true (rad/s)"], rows)


def _lab_robot_rows(r: dict[str, Any], robot: Any) -> Block:
    hz = r["modes"]["R"]["frequency_hz"]
    speed, yaw = _true_motion(robot, hz)
    true_rmin = speed / abs(yaw) if yaw else None
    noise = r["noise"]
    amp_mm = noise["amplitude"] * r["rmin_mm"]
    rows = [["R_min (mm)", _ci(r["rmin_mm"], r["rmin_mm_ci"], ".2f"),
             f"{_num(true_rmin, '.2f')} (true speed / |yaw rate| at {hz:g} Hz)"],
            ["latency (frames)", _num(r["latency_frames"]), _num(robot.latency_frames)],
            ["noise kind", str(noise["kind"]), robot.noise],
            ["noise amplitude (mm per frame)",
             f"{_num(amp_mm, '.3f')} ({_num(noise['amplitude'], '.3g')} identified R_min)",
             f"{_num(robot.amplitude * robot.rmin_mm, '.3f')} "
             f"({_num(robot.amplitude, '.3g')} R_min)"]]
    return ("table", ["quantity", "identified [95 % CI]", "true"], rows)


def _lab_identified(r: dict[str, Any], out: Path, links: _Links) -> list[Block]:
    from hybrid.robot_file import load_robot

    true_file = out / "lab" / "true-robot.toml"
    try:
        robot = load_robot(true_file)
    except (OSError, ValueError) as exc:
        return [("p", f"The true robot file {links.link(true_file)} could not be read "
                      f"({type(exc).__name__}: {exc}).")]
    return [("p", f"What `identify` found in the sweep logs ({links.link(r['robot_file'])}) "
                  f"against the hidden robot ({links.link(true_file)}); the true values are "
                  "the true robot's motion at the frequency `identify` chose for each mode."),
            _lab_modes(r, robot), _lab_robot_rows(r, robot),
            *links.image(r.get("plot", out / "lab" / "response.png"),
                         "identified speed and yaw rate against frequency")]


#: Who the compare rows are, in the order of the ``lab-compare`` command.
_COMPARED = ("tuned for the paper's robot (controller.toml)",
             "tuned for the identified robot (lab/controller.toml)")


def _faster(ratio: Any) -> str:
    """What a paired time ratio (lab / paper) says, or nothing when it is not a number."""
    if not isinstance(ratio, int | float) or not math.isfinite(ratio) or ratio == 1:
        return ""
    return (" (the controller tuned on the identified robot is "
            + ("faster)" if ratio < 1 else "slower)"))


def _lab_compare(r: dict[str, Any]) -> list[Block]:
    rows = [[_COMPARED[k] if k < len(_COMPARED) else row["name"],
             _ci(row["reach_rate"], row["reach_ci"], ".3f"), _num(row["mean_time_s"], ".1f"),
             _num(row["median_time_s"], ".1f"), _num(row["goal_radius_mm"], ".2f")]
            for k, row in enumerate(r["rows"])]
    radii = {round(row["goal_radius_mm"], 6) for row in r["rows"]}
    stop = (f"both stop within {_num(next(iter(radii)), '.3g')} mm of the goal" if len(radii) == 1
            else "each stops at its own goal radius")
    ratios = list(r["paired_time_ratio"].values())
    ratio = "" if not ratios else (
        " Paired time ratio (identified-robot controller / paper-robot controller, mean "
        f"over the runs both reach): {_num(ratios[0], '.3f')}{_faster(ratios[0])}.")
    return [("p", "The controller tuned for the paper's robot (the demo's `tune`) and the one "
                  "tuned for the identified robot, both on the true robot, from the same "
                  f"{r['starts']} random starts with {r['runs_per_start']} runs each under the "
                  f"same noise, seed {r['seed']} (held out: not a tuning seed); {stop}."
                  + ratio),
            ("table", ["controller", "reach rate [95 % CI]", "mean time (s)",
                       "median time (s)", "goal radius (mm)"], rows)]


def _lab_part(by_name: dict[str, dict[str, Any]], name: str, what: str,
              make: Callable[[dict[str, Any]], list[Block]], links: _Links) -> list[Block]:
    """A lab step's blocks, or a line saying the step failed (nothing if it is absent)."""
    s = by_name.get(name)
    if s is None:
        return []
    if s["status"] != "ok" or s["result"] is None:
        return [("p", f"No {what}: step {name} {s['status']} (its error is listed above).")]
    return _section(name, functools.partial(make, s["result"]), s, links)


def _lab(by_name: dict[str, dict[str, Any]], out: Path, links: _Links) -> list[Block]:
    """The lab's first day: a robot unlike the paper's, swept, identified, tuned for."""
    steps = [by_name[n] for n in LAB_STEPS if n in by_name]
    if not steps:
        return []
    items = [f"**{s['name']}** ({s['purpose']}): `{s['command']}` — {s['status']}"
             + (f": {s['error']}" if s["error"] else "") for s in steps]
    twin = [by_name["lab-twin"]] if "lab-twin" in by_name else []
    return [("h2", "A new robot on the bench (the lab's first day)"),
            ("p", "The digital twin's robot is replaced by one that is not the paper's; the "
                  "lab sweeps it, identifies it from the sweep logs, tunes a controller on the "
                  "identified robot file, then runs that controller on the true robot."),
            ("list", items),
            *_lab_part(by_name, "lab-identify", "identified-vs-true table",
                       lambda r: _lab_identified(r, out, links), links),
            *_lab_part(by_name, "lab-compare", "comparison on the true robot", _lab_compare,
                       links),
            *_lab_part(by_name, "lab-twin", "lab twin run",
                       lambda r: [("p", "The unchanged executor with the lab's controller on "
                                        "the twin of the true robot (`--any-robot`: the "
                                        "controller was tuned for the identified file):"),
                                  *_twin(twin, out / "lab" / "twin", links)], links)]


def _optimality(steps: Sequence[dict[str, Any]], links: _Links) -> list[Block]:
    """One row per law: reach and the ratio's median, p90 and max; the first worst start."""
    rows, images = [], []
    for s in steps:
        r = s["result"]
        if s["status"] != "ok" or r is None:
            rows.append([s["name"].removeprefix("optimality-"), s["status"], "", "", "", ""])
            continue
        q, worst = r["ratio"], (r["worst"] or [{}])[0]
        rows.append([f"{r['config']['controller']} ({r['config']['layout']})",
                     f"{r['reach_rate']:.3f}", _num(q["median"]), _num(q["p90"]), _num(q["max"]),
                     f"`{worst['replay']}`" if worst else ""])
        images += [f for f in r.get("files", []) if f.endswith(".png")][:1]
    blocks: list[Block] = [
        ("p", "Noise-free, from random starts (the goal 1.5–15 R_min away, any heading): the "
              "closed loop's time to the goal disc over the fastest path's."),
        ("table", ["law", "reach", "median", "p90", "max", "worst start (replay)"], rows)]
    for f in images:
        blocks += links.image(f, Path(f).parent.name)
    return blocks


def _figures(r: dict[str, Any], links: _Links) -> list[Block]:
    items = [f"{links.link(f['path'], Path(f['path']).name)}: {f['paper']}" for f in r["files"]]
    blocks: list[Block] = [("p", "Each PNG prints the assumptions it used under its axes."),
                           ("list", items + [f"skipped: {n}" for n in r.get("skipped", [])])]
    for f in r["files"]:
        if f["name"] == "fig10_twin":
            blocks += links.image(f["path"], "digital-twin Fig. 10")
    return blocks


def _all_files(out: Path, links: _Links) -> Block:
    skip = {"report.md", "report.html", ".softdubins-demo"}
    files = sorted(p for p in out.rglob("*") if p.is_file() and p.name not in skip)
    groups: dict[str, list[str]] = {}
    for p in files:
        folder = p.parent.relative_to(out).as_posix()
        groups.setdefault("." if folder == "." else folder + "/", []).append(
            links.link(p, p.name))
    return ("list", [f"{folder}: {', '.join(items)}" for folder, items in groups.items()])


_SECTIONS: dict[str, Callable[[dict[str, Any], Path, _Links, dict[str, Any]], list[Block]]] = {
    "plan": lambda r, out, links, s: _plan(r, links),
    "verify": lambda r, out, links, s: _verify(r, out, links),
    "stability": lambda r, out, links, s: _stability(r, links),
    "tune": lambda r, out, links, s: _tune(r, links),
    "export": lambda r, out, links, s: _export(r, out, links, s["note"]),
    "figures": lambda r, out, links, s: _figures(r, links),
}


def _section(name: str, make: Callable[[], list[Block]], step: dict[str, Any],
             links: _Links) -> list[Block]:
    """A step's blocks; a result of an unexpected shape is reported, not fatal."""
    try:
        return make()
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        return [("p", f"The {name} result could not be summarised ({type(exc).__name__}: "
                      f"{exc}); see {links.link(links.out / step['log'], 'its log')}.")]


def build_report(summary: dict[str, Any], out: Path) -> list[Block]:
    """The report's blocks from a demo summary (``DemoResult.to_dict()``).

    Parameters
    ----------
    summary : dict
        The demo summary.
    out : Path
        The demo folder (links are relative to it).
    """
    links = _Links(out)
    steps = summary["steps"]
    failed = [s["name"] for s in steps if s["status"] != "ok"]
    m = summary["machine"]
    blocks: list[Block] = [
        ("h1", "softdubins demo" + (" (quick)" if summary["quick"] else "")),
        ("p", f"{'All steps succeeded' if not failed else 'FAILED steps: ' + ', '.join(failed)}."
              f" Total {summary['seconds']:.0f} s on {m['cores']} cores (load average at start "
              f"{m['load_average_1_5_15']}, at end {m.get('load_average_end')}), Python "
              f"{m['python']}. Every step is the command shown; run it yourself to repeat it."),
        _steps_table(steps, links),
        ("p", "Summary of every step (commands, exit codes, parsed results): "
              + links.link(out / "summary.json") + "; controller file: "
              + links.link(out / "controller.toml") + "."),
    ]
    by_name = {s["name"]: s for s in steps}

    def step_section(name: str, title: str) -> list[Block]:
        s = by_name.get(name)
        if s is None:
            return []
        head: list[Block] = [("h2", title), ("p", f"`{s['command']}` — {s['status']}"
                                                  + (f": {s['error']}" if s["error"] else ""))]
        r = s["result"]
        if r is None or (s["status"] != "ok" and name != "verify"):
            return head
        return head + _section(name, functools.partial(_SECTIONS[name], r, out, links, s), s,
                               links)

    for name, title in [("plan", "Plan (paper §III)"),
                        ("verify", "Verify: closed forms against numerical optimal control"),
                        ("stability", "Stability (paper §IV-C, Figs. 8-9)"),
                        ("tune", "Tune and export"), ("export", "Exported controller")]:
        blocks += step_section(name, title)
    laws = [s for s in steps if s["name"].startswith("optimality-")]
    if laws:
        blocks += [("h2", "How far from the fastest path"),
                   *_section("optimality", lambda: _optimality(laws, links), laws[0], links)]
    twins = [s for s in steps if s["name"].startswith("twin")]
    blocks += [("h2", "Digital twin (paper §V, Fig. 10)"),
               ("p", "The unchanged executor runs on a simulated robot, a rendered camera and a "
                     "simulated DG822; every frame is logged. Commands: "
                     + "; ".join(f"`{s['command']}`" for s in twins) + "."),
               *_section("twin", lambda: _twin(twins, out / "twin", links), twins[0], links),
               *_lab(by_name, out, links),
               *step_section("figures", "The paper's figures"),
               ("h2", "All files"), _all_files(out, links)]
    return blocks


_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")


def _inline_html(text: str) -> str:
    out = html.escape(text, quote=False)
    out = _CODE.sub(lambda m: f"<code>{m.group(1)}</code>", out)
    out = _BOLD.sub(lambda m: f"<b>{m.group(1)}</b>", out)
    return _LINK.sub(lambda m: f'<a href="{html.escape(m.group(2))}">{m.group(1)}</a>', out)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: Sequence[Block]) -> str:
    """Markdown text of the blocks."""
    parts: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2"):
            parts.append(("# " if kind == "h1" else "## ") + b[1])
        elif kind == "p":
            parts.append(b[1])
        elif kind == "code":
            parts.append(f"```text\n{b[1]}\n```")
        elif kind == "list":
            parts.append("\n".join(f"* {item}" for item in b[1]))
        elif kind == "img":
            parts.append(f"![{b[1]}]({b[2]})")
        elif kind == "table":
            header, rows = b[1], b[2]
            lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            parts.append("\n".join(lines))
        else:
            raise ValueError(f"unknown block kind {kind!r}")
    return "\n\n".join(parts) + "\n"


_STYLE = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
          "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;"
          "font-size:90%}img{max-width:48%;margin:4px;vertical-align:top}code{font-size:90%}")


def render_html(blocks: Sequence[Block], *, title: str) -> str:
    """A self-contained HTML page of the blocks (images linked, not embedded)."""
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             f"</title><style>{_STYLE}</style></head><body>"]
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2"):
            parts.append(f"<{kind}>{_inline_html(b[1])}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "code":
            parts.append(f"<pre>{html.escape(b[1])}</pre>")
        elif kind == "list":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
        elif kind == "img":
            src = html.escape(b[2])
            parts.append(f'<a href="{src}"><img src="{src}" alt="{html.escape(b[1])}"></a>')
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(h)}</th>" for h in b[1])
            body = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in row) + "</tr>"
                           for row in b[2])
            parts.append(f"<table><tr>{head}</tr>{body}</table>")
        else:
            raise ValueError(f"unknown block kind {kind!r}")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
