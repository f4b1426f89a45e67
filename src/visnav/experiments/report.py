"""``visnav report DIR``: one self-contained HTML page of every result under
``DIR``.

For a folder made by ``visnav reproduce`` the page follows its steps in
the thesis's order: for each, the thesis result it stands for, visnav's
numbers beside the thesis's (the same rows as ``docs/results.md``,
:data:`visnav.experiments.results_doc.FORMATS`), the target, the figures
(embedded as PNG data, so the page needs nothing beside it and no
network), the command that runs it again, and the versions and config it
ran with. A step that failed shows its error; one that was skipped says
why. Any other folder of results gets one section per ``result.json``.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from visnav.errors import InvalidInputError
from visnav.experiments.results_doc import FORMATS, _generic, _where, collect_results
from visnav.experiments.stage import RESULT_FILE, check_output_path

__all__ = ["render_report", "write_report", "REPORT_FILE"]

REPORT_FILE = "report.html"

_CSS = """
body { font: 15px/1.45 system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.6em 0; } td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; }
th { background: #f3f3f3; text-align: left; } td.v { font-variant-numeric: tabular-nums; }
.status { font-weight: 600; } .done, .reused { color: #1a7f37; } .failed { color: #c0392b; }
.skipped, .not-run, .full-run-only, .not-chosen { color: #8a6d00; }
figure { display: inline-block; margin: 0.5em 1em 0.5em 0; max-width: 100%; }
figure img { max-width: 520px; width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; } code, pre { background: #f6f6f6; }
pre { padding: 0.6em; overflow-x: auto; font-size: 0.8em; max-height: 24em; }
"""


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _rows(env: dict) -> list[tuple[str, str, str]]:
    try:
        return FORMATS.get(env["stage"], _generic)(env["metrics"])
    except (KeyError, TypeError, ValueError):
        return _generic(env["metrics"])


def _figure(folder: Path, rel: str) -> str:
    p = folder / rel
    if not p.is_file():
        return f'<p class="failed">figure {_e(rel)} is missing</p>'
    data = base64.b64encode(p.read_bytes()).decode("ascii")
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{_e(rel)}">'
            f"<figcaption>{_e(rel)}</figcaption></figure>")


def _command(stage: str, folder: Path) -> str:
    return f"visnav {stage} --config {folder / RESULT_FILE} --out {folder}"


def _result_block(env: dict, folder: Path, target: str = "") -> list[str]:
    out = ['<table class="results"><tr><th>quantity</th><th>visnav</th><th>the thesis</th></tr>']
    out += [f'<tr><td>{_e(q)}</td><td class="v">{_e(v)}</td><td class="v">{_e(t)}</td></tr>'
            for q, v, t in _rows(env)]
    out.append("</table>")
    if target:
        out.append(f"<p>Target: {_e(target)}</p>")
    out += [_figure(folder, rel) for rel in env.get("figures") or []]
    vers = env.get("versions") or {}
    out.append(f"<p>Run again: <code>{_e(_command(env['stage'], folder))}</code></p>")
    out.append(f"<p>Measured with {_e(', '.join(f'{k} {v}' for k, v in vers.items()))}; commit "
               f"{_e((env.get('git_commit') or 'no git checkout')[:12])}; "
               f"{(env.get('wall_time_s') or 0) / 60:.1f} min of wall time.</p>")
    out.append(f"<details><summary>config</summary><pre>{_e(json.dumps(env.get('config'), indent=2))}</pre>"
               "</details>")
    return out


def render_report(folder: str | Path) -> str:
    """The HTML page for the results under ``folder``; InvalidInputError
    when there are none or one is of another result format."""
    root = Path(folder)
    results = collect_results(root)  # refuses an empty folder or a result file of another version
    envs = {p.parent.resolve(): env for p, env in results}
    rep_file = root / "reproduce.json"
    sections: list[tuple[str, str, str, list[str]]] = []  # id, title, status, body
    head = ""
    if rep_file.is_file():
        try:
            rep = json.loads(rep_file.read_text())
            steps = rep["steps"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InvalidInputError(f"{rep_file} is not a reproduce record: {exc}") from exc
        head = (f"<p>{'Quick' if rep.get('quick') else 'Full'} reproduction, code {_e(rep.get('code'))}, "
                f"{(rep.get('wall_time_s') or 0) / 60:.1f} min of wall time.</p>")
        for name, st in steps.items():
            status = st.get("status", "?")
            body = [f'<p>{_e(st.get("thesis", ""))}</p>',
                    f'<p class="status {_e(status.replace(" ", "-"))}">{_e(status)}'
                    + (f": {_e(st['error'])}" if st.get("error") else "") + "</p>"]
            env = envs.get((root / st.get("out", name)).resolve())
            if env is not None and status in ("done", "reused"):
                body += _result_block(env, root / st.get("out", name), st.get("target", ""))
            sections.append((name, f"{name} ({st.get('stage', '')})", status, body))
    else:
        for p, env in results:
            rel = p.parent.relative_to(root).as_posix()
            where = _where(env.get("config") or {})
            sections.append((rel.replace("/", "-") or "result", f"{env['stage']}" + (f": {where}" if where else ""),
                             "done", [f"<p>From <code>{_e(rel)}/{RESULT_FILE}</code>.</p>",
                                      *_result_block(env, p.parent)]))
    toc = "".join(f'<li><a href="#{_e(i)}">{_e(t)}</a> <span class="status {_e(s.replace(" ", "-"))}">{_e(s)}'
                  f"</span></li>" for i, t, s, _ in sections)
    parts = ["<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             "<title>visnav: results beside the thesis's</title>", f"<style>{_CSS}</style></head><body>",
             "<h1>visnav: results beside the thesis's</h1>",
             "<p>Each section is one result of <em>Vision-based Robot Navigation using an Online Visual "
             "Experience</em> (D. Santosh Kumar, IIIT Hyderabad, 2008) as visnav measures it: its numbers "
             "beside the thesis's, the figures, and the command that runs it again.</p>", head,
             f'<nav><h2 id="contents">Contents</h2><ol>{toc}</ol></nav>']
    for i, t, _, body in sections:
        parts += [f'<section id="{_e(i)}"><h2>{_e(t)}</h2>', *body, "</section>"]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(folder: str | Path, out_path: str | Path | None = None) -> Path:
    """Write :func:`render_report` of ``folder`` to ``out_path`` (default
    ``folder/report.html``), atomically."""
    out = check_output_path(out_path or Path(folder) / REPORT_FILE, kind="file")
    text = render_report(folder)  # everything is read before anything is written
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    return out
