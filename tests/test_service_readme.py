"""The README's ``advisor serve`` walk-through, run as written against a live service.

Every ``curl`` of the README's block under "On the dispatch path" is sent in order (its method,
route and body read from the README itself) to ``advisor serve fleet`` on a fresh SQLite file,
and what the README prints after it is checked against the answer: the outcome and decision id,
the instruction and change texts, the reason's figure, the safe windows and the first margin row
to the decimals quoted. Then the export writes every decision. So the README cannot drift from
what the service answers (issue 19's "admits and releases jobs with curl as the README shows").

Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

import csv
import json
import re
import shlex
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
httpx = pytest.importorskip("httpx")

from typer.testing import CliRunner  # noqa: E402

from tests import service_procs as sp  # noqa: E402

pytestmark = pytest.mark.service

ROOT = Path(__file__).resolve().parents[1]


def _code(command: str) -> str:
    """A command without its trailing comment (``  # ...``, which may hold an apostrophe)."""
    return command.split("  #")[0]


def readme_block() -> list[tuple[str, list[str]]]:
    """The README's serve block as (command, the lines it prints), continuations joined."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## On the dispatch path: `advisor serve`") :]
    block = section[section.index("```\n") + 4 :]
    block = block[: block.index("```")]
    steps: list[tuple[str, list[str]]] = []
    lines = block.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("$ "):
            command = line[2:]
            # a trailing backslash continues the command, and so does an open quote (a body
            # that spans lines inside its single quotes)
            while command.rstrip().endswith("\\") or _code(command).count("'") % 2:
                i += 1
                command = command.rstrip().removesuffix("\\") + " " + lines[i].strip()
            steps.append((command, []))
        elif steps:
            steps[-1][1].append(line)
        i += 1
    return steps


def curl_call(command: str) -> tuple[str, str, dict | None]:
    """A README ``curl`` as (method, route, JSON body or None)."""
    words = shlex.split(_code(command))
    assert words[0] == "curl", command
    method, route, body = "GET", None, None
    for j, word in enumerate(words):
        if word == "-X":
            method = words[j + 1]
        elif word == "-d":
            body = json.loads(words[j + 1])
        elif word.startswith("$URL"):
            route = word.removeprefix("$URL")
    assert route, command
    return method, route, body


def check_printed(printed: str, answer: dict) -> int:
    """Compare what the README prints with the answer; the number of figures checked."""
    shown = " ".join(printed.split())
    checked = 0
    for key in ("outcome", "job_id", "instruction"):
        for value in re.findall(rf'"{key}": "([^"]+)"', shown):
            assert answer[key] == value, (key, value, answer.get(key))
            checked += 1
    for value in re.findall(r'"decision_id": (\d+)', shown):
        assert answer["decision_id"] == int(value)
        checked += 1
    if '"released": true' in shown:
        assert answer["released"] is True
        checked += 1
    for value in re.findall(r'"text": "([^"]+)"', shown):
        assert answer["change"]["text"] == value
        checked += 1
    for value in re.findall(r'"gpus": (\d+)', shown.split('"change":')[-1][:80]):
        assert answer["change"]["gpus"] == int(value)
        checked += 1
    for value in re.findall(r'"reason": "\.\.\. ([^"]+)"', shown):
        assert answer["reason"].endswith(value), (value, answer["reason"])
        checked += 1
    for value in re.findall(r'"safe_windows_s": (\[\[.*?\]\])', shown):
        quoted = json.loads(value)
        assert len(answer["safe_windows_s"]) == len(quoted)
        for got, want in zip(answer["safe_windows_s"], quoted, strict=True):
            for g, w in zip(got, want, strict=True):
                decimals = len(str(w).split(".")[1]) if "." in str(w) else 0
                assert round(g, decimals) == pytest.approx(w), (got, want)
        checked += 1
    first = re.search(r'"margins": \[\{(.*?)\}', shown)
    if first:
        row = answer["margins"][0]
        for key, value in re.findall(r'"(\w+)": "?([\w.-]+)"?', first.group(1)):
            if key in ("mode", "area"):
                assert row[key] == value
            else:
                decimals = len(value.split(".")[1]) if "." in value else 0
                assert round(row[key], decimals) == pytest.approx(float(value)), (key, row)
            checked += 1
    return checked


def test_the_readme_walk_through_answers_as_printed(tmp_path):
    steps = readme_block()
    curls = [(c, out) for c, out in steps if c.startswith("curl")]
    assert len(curls) >= 6, "the README's serve block lost its curl examples"
    db_url = sp.database_url("sqlite", tmp_path)
    tokens = sp.prepare_database(db_url)
    server = sp.Server(db_url, tokens, tmp_path / "server.log", case="fleet").start()
    checked = 0
    try:
        with server.client("scheduler") as c:
            for command, printed in curls:
                method, route, body = curl_call(command)
                r = c.request(method, route, json=body)
                assert r.status_code == 200, (command, r.text)
                if printed:
                    checked += check_printed("\n".join(printed), r.json())
            decisions = c.get("/v1/decisions").json()
    finally:
        server.stop()
    assert checked >= 15  # the figures the README quotes were all read
    assert [d["outcome"] for d in decisions] == ["admit", "defer", "admit_changed", "released"]

    # the block's last line: the export of the decisions for the compliance file
    (export,) = [c for c, _ in steps if c.startswith("advisor serve export")]
    out = tmp_path / "decisions.csv"
    from advisor.service.cli import serve_app

    args = shlex.split(_code(export))[2:]  # after "advisor serve"
    args = [str(out) if a == "decisions.csv" else a for a in args] + ["--db", db_url]
    result = CliRunner().invoke(serve_app, args)
    assert result.exit_code == 0, result.output
    with out.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["outcome"] for r in rows] == [d["outcome"] for d in decisions]
