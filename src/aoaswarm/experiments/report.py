"""``report.html``: one self-contained page from a reproduction manifest.

:func:`write_report` renders the manifest written by
:func:`aoaswarm.experiments.reproduce.reproduce`: per figure and table the PNG (embedded as a
base64 data URI, so the page needs no other file), the paper's caption, the paper's claims
beside our measured values, the parameters used (marked where they are ours because the paper
is silent, read from the scenario objects), the errata of DESIGN section 9 with their numerical
checks, versions, machine and run time. Every number on the page comes from the manifest.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

#: the paper, for the header and the citation
PAPER = {
    "title": "Optimal Configuration Analysis of AOA Localization and Optimal Heading Angles "
    "Generation Method for UAV Swarms",
    "journal": "IEEE Access",
    "volume": "7",
    "year": "2019",
    "doi": "10.1109/ACCESS.2019.2918299",
}

#: DESIGN section 9, with the key of the numerical check in the manifest (if any)
ERRATA = [
    ("1", "Eq. 13 is 4 det J, not det J (missing factor 1/4); eq. 15 is right."),
    (
        "2",
        "The condition for a tight frame / a real arccos in eq. 19 is the polygon inequality "
        "max|d_m| <= sum_{i!=m} |d_i|, not d_m^2 <= sum_{i!=m} d_i^2 (e.g. d = (1, 1, 1.5) "
        "has a tight frame, Z = 0, which the paper's test rejects).",
    ),
    ("3", "Eq. 19 gives magnitudes; the two angles have opposite signs relative to receiver 1."),
    ("4", "In eq. 28, c0 = 2/r^2 + 1/(beta r^4) (the paper prints 2/r)."),
    ("5", "Eq. 6's second term is loosely written; eqs. 9-10 are right and give h_i = 2/r_i^2."),
    (
        "6",
        "Eq. 1's atan2 arguments: we use phi_i = atan2(y_t - y_i, x_t - x_i), which eq. 8 follows.",
    ),
    (
        "7",
        "The text swaps the meanings of eqs. 42 and 43: eq. 42 is the communication limit "
        "|p_i - p_j| <= c_h, eq. 43 the anti-collision distance |p_i - p_j| >= c_l.",
    ),
    (
        "8",
        "Table 1's two angle columns are not the same angle wrapped two ways (1.53 vs 0.96): "
        "the table is illustrative of the format, not data.",
    ),
]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0 auto;max-width:1180px;
padding:0 1.2em 3em;color:#1b1f23;line-height:1.45}
h1{font-size:1.6em;margin:.8em 0 .2em}h2{font-size:1.25em;margin:1.8em 0 .4em;
border-bottom:1px solid #d0d7de;padding-bottom:.2em}h3{font-size:1.05em;margin:1.2em 0 .3em}
table{border-collapse:collapse;margin:.5em 0 1em;font-size:.9em;width:100%}
th,td{border:1px solid #d0d7de;padding:.3em .5em;text-align:left;vertical-align:top}
th{background:#f6f8fa}td.num{font-variant-numeric:tabular-nums}
.agrees{background:#dafbe1}.disagrees{background:#ffebe9}.partly{background:#fff8c5}
.info,.notcomparable{background:#f6f8fa}.crit{font-size:.85em;color:#57606a}.ours{color:#8250df;font-weight:600}.paperv{color:#0969da}
.changed{color:#cf222e;font-weight:600}
figure{margin:.6em 0}figure img{max-width:100%;height:auto;border:1px solid #d0d7de}
figcaption{font-size:.88em;color:#57606a}.warn{background:#fff8c5;border:1px solid #d4a72c;
padding:.5em .8em}.fail{background:#ffebe9;border:1px solid #cf222e;padding:.5em .8em}
code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.88em}
pre{background:#f6f8fa;padding:.6em;overflow:auto}.small{font-size:.85em;color:#57606a}
nav{display:flex;flex-wrap:wrap;gap:.2em .9em;margin:.6em 0}
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


# -- parameters -------------------------------------------------------------------------------
def _source(description: str | None) -> str:
    d = (description or "").lower()
    if "(ours" in d:
        return "ours"
    if "(paper" in d:
        return "paper"
    return ""


def _fields(model, prefix=""):
    """(dotted name, value, description) of every leaf field of a pydantic model."""
    from pydantic import BaseModel

    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        key = f"{prefix}{name}"
        if isinstance(value, BaseModel):
            yield from _fields(value, key + ".")
        else:
            yield key, value, info.description


#: origin of the scenario fields whose documentation carries no "(paper)"/"(ours)" mark
#: (DESIGN sections 3, 6, 7; the values themselves are always read from the scenarios)
FALLBACK_SOURCE = {
    "swarm.start": "paper",
    "swarm.headings_deg": "paper",
    "emitter.position": "paper",
    "emitter.motion": "paper",
    "noise.model": "paper",
    "noise.samples": "ours",
    "noise.variance_term": "paper",
    "constraints.r_low": "paper",
    "constraints.r_high": "paper",
    "constraints.c_low": "paper",
    "estimator.kind": "ours",  # EKF with scatter (the paper names ML or pseudo-linear)
    "estimator.scatter": "ours",
    "estimator.prior": "ours",
    "comms.latency_steps": "ours",
    "comms.loss_prob": "ours",
    "comms.range_limited": "ours",
    "seed": "ours",
}


def parameter_rows(scenarios: dict, *, localization: str = "preset") -> list[dict]:
    """Rows ``{field, value, source, description}`` of the scenarios used (name -> Scenario).

    ``source``: ``"paper"`` or ``"ours"``, from the field's documented origin (the scenario
    models mark their defaults; :data:`FALLBACK_SOURCE` for unmarked ones); ``"changed by
    --set"`` where this run overrode a preset value; ``"this run (preset: X)"`` for the Monte
    Carlo size and seed when they differ from the preset's; ``"paper (localization)"`` for
    the estimator fields that ``localization="paper"`` set. Fields whose value differs between
    the scenarios list each scenario's value.
    """
    from ..sim import preset
    from .figures_base import PAPER_LOCALIZATION

    rows: dict[str, dict] = {}
    for name, sc in scenarios.items():
        base = dict((k, v) for k, v, _ in _fields(preset(name)))
        for key, value, desc in _fields(sc):
            if key.startswith("planner.") or key == "name":
                continue
            text = json.dumps(value) if isinstance(value, tuple | list | dict) else str(value)
            src = _source(desc) or FALLBACK_SOURCE.get(key, "")
            row = rows.setdefault(
                key,
                {
                    "field": key,
                    "values": {},
                    "source": src,
                    "description": desc or "",
                    "changed": None,
                },
            )
            row["values"][name] = text
            if base.get(key) != value:
                row["changed"] = (base.get(key),)
    out = []
    for row in rows.values():
        vals = row.pop("values")
        uniq = sorted(set(vals.values()))
        row["value"] = (
            uniq[0] if len(uniq) == 1 else "; ".join(f"{k}: {v}" for k, v in vals.items())
        )
        was = row.pop("changed")
        if was is not None:
            paper_value = PAPER_LOCALIZATION.get(row["field"], was)
            if row["field"] in ("runs", "steps", "seed"):
                row["source"] = f"this run (preset: {was[0]}, {row['source'] or '-'})"
            elif localization == "paper" and str(paper_value) == row["value"]:
                row["source"] = f"paper's localization (preset: {was[0]})"
            else:
                row["source"] = "changed by --set"
        out.append(row)
    return out


# -- rendering --------------------------------------------------------------------------------
def _img(out: Path, name: str | None, alt: str) -> str:
    if not name:
        return ""
    p = out / name
    if not p.is_file():
        return f'<p class="fail">image {_e(name)} missing</p>'
    b64 = base64.b64encode(p.read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{b64}" alt="{_e(alt)}">'


def _cls(verdict: str) -> str:
    return verdict.replace(" ", "")


def rerun_command(task: str, profile: str) -> str:
    """The one command that reruns the figure task ``task`` at this run's size."""
    flag = {"tiny": " --tiny", "quick": " --quick"}.get(profile, "")
    return f"aoaswarm reproduce{flag} --only {task} --out DIR"


def _claims_table(claims, *, with_key: str | None = None, profile: str = "quick") -> str:
    if not claims:
        return ""
    head = "<tr>" + ("<th>figure</th>" if with_key else "")
    head += (
        "<th>quantity</th><th>paper</th><th>criterion (fixed before the run)</th>"
        "<th>ours (this run)</th><th>verdict</th>"
    )
    head += "<th>data and rerun</th></tr>" if with_key else "</tr>"
    rows = []
    for c in claims:
        key = f"<td><a href='#{_e(c['_key'])}'>{_e(c['_key'])}</a></td>" if with_key else ""
        link = ""
        if with_key:
            data = c.get("_data")
            d = f"<a href='{_e(data)}'>{_e(data)}</a><br>" if data else ""
            cmd = rerun_command(c.get("_task") or c["_key"], profile)
            link = f"<td class='small'>{d}<code>{_e(cmd)}</code></td>"
        rows.append(
            f"<tr class='{_e(_cls(c['verdict']))}'>{key}<td>{_e(c['what'])}</td>"
            f"<td class='paperv'>{_e(c['paper'])}</td>"
            f"<td class='crit'>{_e(c.get('criterion', ''))}</td>"
            f"<td class='num'>{_e(c['ours'])}</td>"
            f"<td>{_e(c['verdict'])}</td>{link}</tr>"
        )
    return f"<table>{head}{''.join(rows)}</table>"


def verdict_counts(records) -> dict:
    """Counts of the verdicts of the paper's claims (every group but ``extra``), of our own
    checks (``extra``) and of the measurement rows (``info``)."""
    from .verdicts import INFO, VERDICTS

    paper = {v: 0 for v in VERDICTS}
    own = {v: 0 for v in VERDICTS}
    info = 0
    for r in records:
        for c in r["claims"]:
            if c["verdict"] == INFO:
                info += 1
            elif r.get("group") == "extra":
                own[c["verdict"]] += 1
            else:
                paper[c["verdict"]] += 1
    return {"paper": paper, "own": own, "info": info}


def _kv_table(d: dict) -> str:
    if not d:
        return ""

    def cell(v):
        return _e(json.dumps(v) if isinstance(v, list | dict) else v)

    rows = "".join(f"<tr><th>{_e(k)}</th><td>{cell(v)}</td></tr>" for k, v in d.items())
    return f"<table class='small'>{rows}</table>"


def _record(out: Path, r: dict, profile: str = "quick") -> str:
    parts = [f"<section id='{_e(r['key'])}'><h3>{_e(r['title'])}</h3>"]
    parts.append(
        f"<figure>{_img(out, r.get('image'), r['title'])}"
        f"<figcaption><b>Caption:</b> {_e(r['caption'])}</figcaption></figure>"
    )
    parts.append(_claims_table(r["claims"], profile=profile))
    for n in r.get("notes") or []:
        parts.append(f"<p class='small'>{_e(n)}</p>")
    if r.get("params"):
        parts.append(
            "<details><summary class='small'>parameters of this panel</summary>"
            f"{_kv_table(r['params'])}</details>"
        )
    if r.get("data"):
        parts.append(
            f"<p class='small'>data: <a href='{_e(r['data'])}'>{_e(r['data'])}</a>"
            f" &middot; {r.get('seconds', 0):.1f} s &middot; rerun: "
            f"<code>{_e(rerun_command(r.get('task') or r['key'], profile))}</code></p>"
        )
    parts.append("</section>")
    return "".join(parts)


def _settings_table(s: dict) -> str:
    from .reproduce import PROFILES

    full = PROFILES["full"]
    rows = []
    for k, v in s.items():
        ref = full.get(k)
        ref = json.dumps(list(ref) if isinstance(ref, tuple) else ref)
        mark = ""
        if k in full and ref != json.dumps(v):
            mark = f" <span class='small'>(full run: {_e(ref)})</span>"
        rows.append(f"<tr><th>{_e(k)}</th><td>{_e(json.dumps(v))}{mark}</td></tr>")
    return f"<table class='small'>{''.join(rows)}</table>"


def _errata(checks: dict) -> str:
    items = []
    for num, text in ERRATA:
        chk = checks.get(num)
        extra = ""
        if chk:
            code = _e(json.dumps(chk))
            extra = f"<br><span class='small'>checked in this run: <code>{code}</code></span>"
        items.append(f"<li><b>{_e(num)}.</b> {_e(text)}{extra}</li>")
    return f"<ol style='list-style:none;padding-left:0'>{''.join(items)}</ol>"


_SAFETY_INTRO = (
    "The constraints of eqs. 39-43 checked on the true paths (DESIGN section 12), per planner "
    "and scenario."
)
_GENERALITY_INTRO = (
    "The DCAG models that flew and their envelopes (DESIGN section 13): a model flies only "
    "inside the envelope its labels were made for."
)


def _section(out: Path, recs, group: str, title: str, profile: str, intro: str) -> str:
    mine = [r for r in recs if r.get("group") == group]
    body = f"<h2 id='{group}'>{_e(title)}</h2><p class='small'>{_e(intro)}</p>"
    if not mine:
        return body + (
            f"<p class='warn'>No {_e(group)} task ran in this reproduction "
            f"(<code>{_e(rerun_command(group, profile))}</code>).</p>"
        )
    return body + "".join(_record(out, r, profile) for r in mine)


def _findings(manifest: dict) -> str:
    from .findings import findings

    items = []
    for f in findings(manifest):
        nums = "".join(f"<li>{_e(n)}</li>" for n in [*f.numbers, *f.this_run])
        tests = "".join(f"<li><code>{_e(t)}</code></li>" for t in f.tests)
        src = f"<p class='small'>Measured: {_e(f.source)}</p>" if f.source else ""
        items.append(
            f"<section id='finding-{_e(f.key)}' class='finding'><h3>{_e(f.title)}</h3>"
            f"<p>{_e(f.statement)}</p><ul>{nums}</ul>{src}"
            f"<p class='small'>Shown by:</p><ul class='small'>{tests}</ul></section>"
        )
    return (
        "<h2 id='findings'>Findings</h2><p class='small'>Where the paper does not hold or "
        "needed a correction, with the number and the test that shows it.</p>" + "".join(items)
    )


def render(manifest: dict, out) -> str:
    """The report page (HTML text) of a manifest whose files are in ``out``."""
    out = Path(out)
    s = manifest["settings"]
    recs = manifest["records"]
    claims = []
    for r in recs:
        for c in r["claims"]:
            claims.append({**c, "_key": r["key"], "_data": r.get("data"), "_task": r.get("task")})
    counts = verdict_counts(recs)
    pc, oc = counts["paper"], counts["own"]
    profile = s["profile"]
    m = manifest.get("machine", {})
    body = [
        f"<h1>aoaswarm: reproduction of the paper</h1>"
        f"<p><i>{_e(PAPER['title'])}</i>, {_e(PAPER['journal'])} {_e(PAPER['volume'])} "
        f"({_e(PAPER['year'])}), doi:<a href='https://doi.org/{_e(PAPER['doi'])}'>"
        f"{_e(PAPER['doi'])}</a></p>"
    ]
    body.append(
        f"<p>Profile <b>{_e(s['profile'])}</b>, {_e(s['runs'])} Monte Carlo runs per closed-loop "
        f"figure, seed {_e(s['seed'])}; started {_e(manifest['started'])}, run time "
        f"<b>{manifest['seconds']:.1f} s</b> on {_e(m.get('cpu', '?'))} ({_e(m.get('cores', '?'))} "
        f"cores).</p><p id='verdicts'><b>Paper claims: {pc['agrees']} agree, {pc['partly']} "
        f"partly, {pc['disagrees']} disagree, {pc['not comparable']} not comparable.</b> "
        f"Checks of our own (beyond the paper): {oc['agrees']} agree, {oc['partly']} partly, "
        f"{oc['disagrees']} disagree. {counts['info']} further rows are measurements "
        "without a paper claim. Each verdict follows the criterion printed beside it, fixed "
        "in the code before the run (aoaswarm.experiments.verdicts).</p>"
    )
    from .reproduce import PROFILES

    full = {k: list(v) if isinstance(v, tuple) else v for k, v in PROFILES["full"].items()}
    reduced = [
        f"{k} = {json.dumps(s[k])} (full: {json.dumps(v)})"
        for k, v in full.items()
        if k in s and s[k] != v
    ]
    if reduced:
        body.append(
            f"<p class='small'>What this {_e(s['profile'])} run reduces against the full "
            f"reproduction: {_e('; '.join(reduced))}.</p>"
        )
    if manifest.get("interrupted") or not manifest.get("complete", True):
        pend = ", ".join(manifest.get("pending", []))
        body.append(
            f"<p class='warn'>This run was interrupted or incomplete: the figures below "
            f"are those that finished. Not done: {_e(pend) or 'see the task list'}.</p>"
        )
    failed = [t for t in manifest.get("tasks", []) if t["status"] == "failed"]
    for t in failed:
        body.append(
            f"<div class='fail'><b>{_e(t['key'])} failed:</b> {_e(t['error'])}"
            f"<pre>{_e(t.get('traceback', ''))}</pre></div>"
        )
    nav = "".join(f"<a href='#{_e(r['key'])}'>{_e(r['key'])}</a>" for r in recs)
    body.append(
        f"<nav class='small'>{nav}<a href='#findings'>findings</a><a href='#safety'>safety"
        f"</a><a href='#generality'>generality</a><a href='#parameters'>parameters</a>"
        f"<a href='#errata'>errata</a><a href='#versions'>versions</a></nav>"
    )
    body.append("<h2 id='summary'>Paper claims beside our measurements</h2>")
    body.append(_claims_table(claims, with_key="figure", profile=profile))
    body.append(_findings(manifest))
    body.append("<h2 id='figures'>Figures and tables of the paper</h2>")
    body += [_record(out, r, profile) for r in recs if r.get("group", "paper") == "paper"]
    body.append(_section(out, recs, "safety", "Safety", profile, _SAFETY_INTRO))
    body.append(_section(out, recs, "generality", "Generality", profile, _GENERALITY_INTRO))
    body.append("<h2 id='extras'>Beyond the paper</h2>")
    body += [_record(out, r, profile) for r in recs if r.get("group") == "extra"]
    body.append(
        "<h2 id='parameters'>Parameters</h2><p class='small'>From the scenario objects "
        "of this run. <span class='paperv'>paper</span>: given by the paper; "
        "<span class='ours'>ours</span>: the paper is silent, our choice.</p>"
    )
    prow = []
    for p in manifest.get("parameters", []):
        cls = {"ours": "ours", "paper": "paperv"}.get(p["source"], "changed" if p["source"] else "")
        prow.append(
            f"<tr><td><code>{_e(p['field'])}</code></td><td class='num'>{_e(p['value'])}"
            f"</td><td class='{cls}'>{_e(p['source'] or '-')}</td>"
            f"<td class='small'>{_e(p['description'])}</td></tr>"
        )
    body.append(
        "<table><tr><th>field</th><th>value</th><th>source</th><th>meaning</th></tr>"
        + "".join(prow)
        + "</table>"
    )
    body.append("<h3>Run settings</h3>" + _settings_table(s))
    body.append("<h2 id='errata'>Errata of the paper (DESIGN section 9)</h2>")
    body.append(_errata(manifest.get("errata", {})))
    body.append(
        "<h2 id='versions'>Versions and tasks</h2>" + _kv_table(manifest.get("versions", {}))
    )
    body.append(
        _kv_table(
            {
                t["key"]: f"{t['status']} ({t.get('seconds', 0):.1f} s)"
                for t in manifest.get("tasks", [])
            }
        )
    )
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>aoaswarm reproduction report</title>"
        f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n"
    )


def write_report(manifest: dict, out) -> Path:
    """Write ``out/report.html`` for ``manifest``; returns its path."""
    out = Path(out)
    p = out / "report.html"
    tmp = out / "report.html.part"
    tmp.write_text(render(manifest, out), encoding="utf-8")
    tmp.replace(p)
    return p
