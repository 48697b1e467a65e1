"""How the headline reads, wherever it is printed: ``slosh pot``, ``slosh report``, the end
of ``slosh submit --wait`` (and ``make demo``), the viewer; the jobs page formats the same
cells in JavaScript (``gateway/static/jobs.html``, checked against ``cells`` by its test).

Everything here only formats a ``slosh.v1.Stats`` message: the figures are computed once,
by the analytics engine (``services.analytics.stats``).
"""

from __future__ import annotations

import csv
import io
import json
import math

from services.wire.models import RELIABILITY_FLAGS as FLAGS, Headline, StatsMsg, StatsRow

TABLE_FOOTNOTE = ("0.0 in K-Ave k / M-Ave m: fewer peaks than the column needs (k, or m for one peak in the "
                  "top 1/m), the convention of the paper's Tables 4-6")
T46_KEYS = ("k_ave_3", "k_ave_5", "k_ave_10", "m_ave_3", "m_ave_5", "m_ave_10")


def columns(msg: StatsMsg) -> list[str]:
    """The headline columns, in order (their titles as printed)."""
    e = f"{msg.e_target * 100:g}%"
    return ["Probe", "n", "max", f"P(E={e}) [90% CI]", f"{msg.storm_h:g}-h max [90% CI]", "conv.",
            "flagged rel/ham/cap", "verdict"]


def _num(v: float) -> str:
    """Three significant digits, fixed point (the page's ``num`` does the same with toFixed)."""
    if v == 0 or not math.isfinite(v):
        return f"{v:.0f}" if v == 0 else str(v)
    return f"{v:.{min(6, max(0, 2 - math.floor(math.log10(abs(v)))))}f}"


def _with_ci(h: Headline, key: str) -> str:
    v = getattr(h, key)
    if v is None:
        return h.why.get(key, "n/a")
    ci = getattr(h, key + "_ci")
    return f"{_num(v)} [{_num(ci[0])}, {_num(ci[1])}]" if ci is not None else _num(v)


def cells(row: StatsRow, msg: StatsMsg, clean: bool = False) -> list[str]:
    """One probe's headline as printed (the same strings on the jobs page)."""
    h = row.clean if clean else row.headline
    if h is None:
        return [row.probe, str(row.count)] + ["n/a"] * (len(columns(msg)) - 2)
    conv = h.why.get("convergence", "n/a") if h.convergence is None else f"{h.convergence * 100:.1f}%"
    flagged = "excluded" if clean else "/".join(str(row.flagged.get(f, 0)) for f in FLAGS)
    return [row.probe, str(h.n), _num(h.max) if h.max is not None else h.why.get("max", "n/a"),
            _with_ci(h, "p_at_e"), _with_ci(h, "mpm_3h"), conv, flagged, h.verdict]


def _grid(head: list[str], body: list[list[str]], right=frozenset({1, 2, 5})) -> str:
    """Columns padded to their widest cell; those in ``right`` right-aligned."""
    w = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
    fmt = lambda r: "  ".join(c.rjust(w[i]) if i in right else c.ljust(w[i]) for i, c in enumerate(r)).rstrip()  # noqa: E731
    return "\n".join([fmt(head)] + [fmt(r) for r in body])


def summary_line(msg: StatsMsg) -> str:
    rec = "" if msg.record_h_ship is None else f", record {msg.record_h_ship:.2g} h of {msg.storm_h:g} h (ship)"
    return (f"{msg.job}: {msg.impacts} impacts over {msg.threshold_bar_ship:g} bar{rec}; pressures in bar at ship "
            f"scale; warm-up {msg.warmup:g} s (simulated) excluded{'' if msg.final else '; so far'}")


def _chosen(msg: StatsMsg, probes: list[str] | None) -> list[StatsRow]:
    return [r for r in msg.rows if not probes or r.probe in probes]


def _with_flags(rows: list[StatsRow]) -> list[StatsRow]:
    return [r for r in rows if any(r.flagged.get(f) for f in FLAGS)]


def notes(msg: StatsMsg) -> list[str]:
    """The run's warnings, then each probe's fit warnings."""
    return list(msg.warnings) + [f"{r.probe}: {w}" for r in msg.rows for w in r.fit_warnings]


def shown(msg: StatsMsg, probes: list[str] | None = None) -> tuple[list[StatsRow], list[str]]:
    """The rows the headline lists (the chosen probes with impacts) and the names of the
    probes without impacts (one line instead of a row each)."""
    rows = _chosen(msg, probes)
    return [r for r in rows if r.count], [r.probe for r in rows if not r.count]


def table(msg: StatsMsg, probes: list[str] | None = None) -> str:
    """The headline table as text, then the run's warnings and the fit's."""
    rows, empty = shown(msg, probes)
    out = [summary_line(msg)]
    if rows:
        out.append(_grid(columns(msg), [cells(r, msg) for r in rows]))
    if empty:
        out.append(f"no impacts: {', '.join(empty)}")
    flagged = _with_flags(rows)
    if flagged:
        out += ["", "without the flagged impacts (reliability limits, Table 3):",
                _grid(columns(msg), [cells(r, msg, clean=True) for r in flagged])]
    shown_notes = list(msg.warnings) + [f"{r.probe}: {w}" for r in rows for w in r.fit_warnings]
    if shown_notes:
        out += [""] + [f"warning: {n}" for n in shown_notes]
    return "\n".join(out)


def tables_4_6(msg: StatsMsg, probes: list[str] | None = None) -> str:
    """The paper's Tables 4-6 layout, footnoted."""
    head = ["Probe", "Peak Nb. #"] + [f"K-Ave {k} (bar)" for k in (3, 5, 10)] + [f"M-Ave {m} (bar)" for m in (3, 5, 10)]
    body = [[r.probe, str(r.count)] + [f"{getattr(r, k):.1f}" for k in T46_KEYS] for r in _chosen(msg, probes)]
    return _grid(head, body, right=range(1, len(head))) + f"\n({TABLE_FOOTNOTE})"


def text(msg: StatsMsg, probes: list[str] | None = None) -> str:
    """What a terminal shows at the end: the headline, then the Tables 4-6 layout."""
    return "\n".join([table(msg, probes), "", "Tables 4-6 layout (bar, ship scale):", tables_4_6(msg, probes)])


def markdown(msg: StatsMsg) -> str:
    """The headline as Markdown tables (with impacts; then without the flagged ones)."""
    head = columns(msg)
    esc = lambda c: c.replace("|", "\\|")  # noqa: E731
    grid = lambda body: ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [  # noqa: E731
        "| " + " | ".join(esc(c) for c in r) + " |" for r in body]
    rows, empty = shown(msg)
    lines = grid([cells(r, msg) for r in rows])
    if empty:
        lines += ["", f"no impacts: {', '.join(empty)}"]
    flagged = _with_flags(rows)
    if flagged:
        lines += ["", "Without the flagged impacts:", ""] + grid([cells(r, msg, clean=True) for r in flagged])
    return "\n".join(lines)


def as_json(msg: StatsMsg, probes: list[str] | None = None) -> str:
    """The rows with nulls for what cannot be computed, each with its reason (``why``)."""
    return json.dumps({k: v for k, v in msg.model_dump(mode="json").items() if k != "rows"}
                      | {"rows": [r.model_dump(mode="json") for r in _chosen(msg, probes)]},
                      indent=1)


CSV_KEYS = ["probe", "n", "max", "p_at_e", "p_at_e_lo", "p_at_e_hi", "mpm_3h", "mpm_3h_lo", "mpm_3h_hi",
            "convergence", "verdict", "beyond_reliable", "beyond_hammer", "capped", "count", "k_ave_3", "k_ave_5",
            "k_ave_10", "m_ave_3", "m_ave_5", "m_ave_10", "why"]


def as_csv(msg: StatsMsg, probes: list[str] | None = None) -> str:
    """One line per probe; an uncomputable value is empty (null) and ``why`` says why."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_KEYS)
    for r in _chosen(msg, probes):
        h = r.headline
        ci = lambda k: (None, None) if h is None or getattr(h, k) is None else getattr(h, k)  # noqa: E731
        g = lambda k: None if h is None else getattr(h, k)  # noqa: E731
        vals = {"probe": r.probe, "n": g("n"), "max": g("max"), "p_at_e": g("p_at_e"), "p_at_e_lo": ci("p_at_e_ci")[0],
                "p_at_e_hi": ci("p_at_e_ci")[1], "mpm_3h": g("mpm_3h"), "mpm_3h_lo": ci("mpm_3h_ci")[0],
                "mpm_3h_hi": ci("mpm_3h_ci")[1], "convergence": g("convergence"), "verdict": g("verdict"),
                **{f: r.flagged.get(f, 0) for f in FLAGS}, "count": r.count,
                **{k: getattr(r, k) for k in T46_KEYS},
                "why": "; ".join(f"{k}: {v}" for k, v in (h.why.items() if h else []))}
        w.writerow(["" if vals[k] is None else (f"{vals[k]:.6g}" if isinstance(vals[k], float) else vals[k])
                    for k in CSV_KEYS])
    return buf.getvalue()
