"""``advisor serve``'s commands through typer's CliRunner on ``serve_app``: the CASE form (uvicorn
stood in for), ``token create``, ``export --csv``; bad input; and the web stack imported only by
the service."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

pytest.importorskip("fastapi")

from typer.testing import CliRunner

from advisor.service import cli
from advisor.service.app import create_app
from advisor.service.auth import hash_token, verify_token
from advisor.service.db import Database
from tests import service_helpers as sh

runner = CliRunner()


@pytest.fixture
def uvicorn_calls(monkeypatch):
    """uvicorn.run recorded instead of serving (and the environment the command sets for the
    workers restored afterwards)."""
    import uvicorn

    from advisor.service import app as service_app

    for name in (service_app.ENV_CASE, service_app.ENV_DB, service_app.ENV_PRIVATE):
        monkeypatch.setenv(name, "")
    monkeypatch.setenv(service_app.ENV_K8S_OPEN, "")

    calls: list[dict] = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append({"app": app, **kw}))
    return calls


def test_serve_case_listens_on_localhost_by_default(tmp_path, monkeypatch, uvicorn_calls):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(cli.serve_app, ["fleet"])
    assert res.exit_code == 0, res.output
    (call,) = uvicorn_calls
    assert call["host"] == "127.0.0.1"
    assert call["port"] == 8750
    assert call["workers"] == 1
    assert call["timeout_keep_alive"] == 5  # uvicorn's own default
    assert call["access_log"] is False  # each decision is logged once, and audited
    assert call["ssl_certfile"] is None
    assert call["app"] == "advisor.service.app:app_from_env"
    # one command, no set-up: the default database is a file here, migrated
    assert (tmp_path / "advisor-serve.db").is_file()


def test_serve_case_with_options(tmp_path, monkeypatch, uvicorn_calls):
    from advisor.service import app as service_app

    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    cert.write_text("x")
    key.write_text("y")
    db = f"sqlite:///{tmp_path / 'x.db'}"
    args = [str(sh.case_path()), "--db", db, "--host", "0.0.0.0", "--port", "9001"]
    args += ["--tls-cert", str(cert), "--tls-key", str(key), "--workers", "2", "--private"]
    args += ["--keep-alive", "75", "--access-log"]
    res = runner.invoke(cli.serve_app, args)
    assert res.exit_code == 0, res.output
    (call,) = uvicorn_calls
    assert (call["host"], call["port"], call["workers"]) == ("0.0.0.0", 9001, 2)
    assert call["timeout_keep_alive"] == 75
    assert call["access_log"] is True
    assert (call["ssl_certfile"], call["ssl_keyfile"]) == (str(cert), str(key))
    # what the workers' factory reads
    import os

    assert os.environ[service_app.ENV_CASE] == str(sh.case_path().resolve())
    assert os.environ[service_app.ENV_DB] == db
    assert os.environ[service_app.ENV_PRIVATE] == "1"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no-such.yaml"], "no-such.yaml: no such file"),
        (["fleet", "--tls-cert", "c.pem"], "--tls-cert: needs both --tls-cert and --tls-key"),
        (["fleet", "--db", "nonsense://"], "--db:"),
        (["fleet", "--db", "sqlite:///no/such/dir/x.db"], "--db: no such folder"),
        # nothing listens on port 1 of this machine; the password is not shown
        (["fleet", "--db", "postgresql+psycopg://u:pw@127.0.0.1:1/x"], "u:***@127.0.0.1:1/x"),
    ],
)
def test_bad_input_is_one_message_and_exit_2(tmp_path, monkeypatch, uvicorn_calls, args, message):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(cli.serve_app, args)
    assert res.exit_code == 2
    assert message in res.stderr
    assert "Traceback" not in res.output
    assert uvicorn_calls == []


def test_token_create_prints_the_token_once_and_stores_its_hash(tmp_path):
    db = f"sqlite:///{tmp_path / 't.db'}"
    res = runner.invoke(
        cli.serve_app, ["token", "create", "--role", "scheduler", "--name", "slurm", "--db", db]
    )
    assert res.exit_code == 0, res.output
    token = res.stdout.strip()
    assert len(token) >= 43
    assert token not in res.stderr
    database = Database(db)
    with database.read() as s:
        actor = verify_token(s, token)
        from sqlalchemy import text

        stored = [r[0] for r in s.execute(text("SELECT sha256 FROM tokens"))]
    database.dispose()
    assert (actor.name, actor.role) == ("slurm", "scheduler")
    assert stored == [hash_token(token)]
    res = runner.invoke(cli.serve_app, ["token", "create", "--role", "root", "--db", db])
    assert res.exit_code == 2


def test_export_csv_writes_every_decision_since(tmp_path):
    from fastapi.testclient import TestClient

    url = f"sqlite:///{tmp_path / 'e.db'}"
    app = create_app(sh.CASE, url)
    tokens = sh.make_tokens(app.state.db)
    h = tokens.header("scheduler")
    with TestClient(app) as client:
        a = client.post("/v1/admissions", json=sh.body("k1", name="a"), headers=h).json()
        b = client.post("/v1/admissions", json=sh.body("k2", name="b", gpus=10**6), headers=h)
        b = b.json()
    app.state.db.dispose()
    out = tmp_path / "decisions.csv"
    res = runner.invoke(cli.serve_app, ["export", "--csv", str(out), "--db", url])
    assert res.exit_code == 0, res.output
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert [r["decision_id"] for r in rows] == [str(a["decision_id"]), str(b["decision_id"])]
    assert [r["outcome"] for r in rows] == ["admit", "defer"]
    assert rows[0]["actor"] == "slurm-1"
    assert rows[0]["case_hash"] == a["case_hash"]
    assert json.loads(rows[0]["request_json"]) == sh.body("k1", name="a")
    assert json.loads(rows[1]["margins_json"]) == b["margins"]
    assert float(rows[1]["binding_margin_mhz"]) == pytest.approx(b["binding"]["margin_mhz"])
    # --since the second decision
    res = runner.invoke(
        cli.serve_app, ["export", "--csv", str(out), "--db", url, "--since", b["created_at"]]
    )
    assert res.exit_code == 0
    with out.open() as f:
        assert [r["outcome"] for r in csv.DictReader(f)] == ["defer"]
    res = runner.invoke(
        cli.serve_app, ["export", "--csv", str(tmp_path / "no" / "x.csv"), "--db", url]
    )
    assert res.exit_code == 2
    assert "no such folder" in res.stderr


def test_the_rest_of_advisor_imports_without_the_web_stack():
    code = (
        "import sys, advisor.cli, advisor.service.cli\n"
        "web = [m for m in ('fastapi', 'starlette', 'uvicorn', 'sqlalchemy', 'alembic',"
        " 'prometheus_client') if m in sys.modules]\n"
        "print(','.join(web))"
    )
    import os
    from pathlib import Path

    import advisor

    root = str(Path(advisor.__file__).resolve().parents[1])  # this checkout's advisor
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.strip() == ""


def test_registered_under_the_main_command_the_case_form_still_works(
    tmp_path, monkeypatch, uvicorn_calls
):
    import typer

    monkeypatch.chdir(tmp_path)
    main = typer.Typer()

    @main.command()
    def screen() -> None:
        """A sibling command, as advisor's own."""

    main.add_typer(cli.serve_app, name="serve")
    res = runner.invoke(main, ["serve", "fleet", "--port", "9100"])
    assert res.exit_code == 0, res.output
    assert [c["port"] for c in uvicorn_calls] == [9100]
    res = runner.invoke(main, ["serve", "token", "create", "--role", "viewer"])
    assert res.exit_code == 0
    assert len(res.stdout.strip()) >= 43


def test_serving_a_case_the_running_jobs_do_not_fit_is_exit_2(tmp_path, monkeypatch, uvicorn_calls):
    import yaml
    from fastapi.testclient import TestClient

    from advisor.case import load_case

    url = f"sqlite:///{tmp_path / 's.db'}"
    app = create_app(sh.CASE, url)
    tokens = sh.make_tokens(app.state.db)
    with TestClient(app) as client:
        body = sh.body("k1", name="h", site="harbor")
        assert (
            client.post("/v1/admissions", json=body, headers=tokens.header("admin")).json()[
                "outcome"
            ]
            == "admit"
        )
    app.state.db.dispose()
    data = load_case(sh.CASE).model_dump(mode="json", exclude_none=True)
    del data["sites"]["harbor"]
    data["jobs"] = [j for j in data["jobs"] if j["site"] != "harbor"]
    (tmp_path / "other.yaml").write_text(yaml.safe_dump(data))
    res = runner.invoke(cli.serve_app, [str(tmp_path / "other.yaml"), "--db", url])
    assert res.exit_code == 2
    assert "running job 'h': job.site: no such site" in res.stderr
    assert uvicorn_calls == []


def test_as_advisors_lazy_sub_app_the_three_forms_work(tmp_path, monkeypatch, uvicorn_calls):
    # the main command registers serve_app as a lazy sub-app (advisor.cli.common.add_lazy_typer)
    from advisor.cli import app, common

    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(
        common.LAZY_APPS, "serve", common.LazyApp("advisor.service.cli:serve_app", "serve")
    )
    res = runner.invoke(app, ["serve", "fleet", "--port", "9200"])
    assert res.exit_code == 0, res.output
    assert [c["port"] for c in uvicorn_calls] == [9200]
    res = runner.invoke(app, ["serve", "token", "create", "--role", "admin"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["serve", "export", "--csv", str(tmp_path / "d.csv")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "d.csv").read_text().startswith("decision_id,created_at,")


def test_the_case_commands_usage_names_advisor_serve_not_its_hidden_run():
    # `advisor serve CASE` is the hidden `run` command behind the group; its usage line (in
    # --help and in a usage error) once read "advisor serve run [OPTIONS] {case}"
    res = runner.invoke(cli.serve_app, ["fleet", "--help"], prog_name="advisor serve")
    assert res.exit_code == 0, res.output
    first = res.output.splitlines()[0]
    assert first.startswith("Usage: advisor serve [OPTIONS]"), first
    assert "CASE" in first
    assert " run " not in first
    res = runner.invoke(cli.serve_app, ["fleet", "--port", "x"], prog_name="advisor serve")
    assert res.exit_code == 2
    assert "Usage: advisor serve [OPTIONS]" in res.output
