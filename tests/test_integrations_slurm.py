"""Slurm: ``job_submit.lua`` run by a real Lua interpreter (Debian's ``lua5.4``) with a stub of
slurmctld's ``slurm`` table, and the ``PrologSlurmctld`` / ``EpilogSlurmctld`` pair against a
live HTTP service speaking the admission contract (``tests/test_integrations_double.py``; the
lead switches these to ``advisor serve`` at merge).

The stub keeps what ``src/plugins/job_submit/lua/job_submit_lua.c`` defines: the plugin returns
``slurm.SUCCESS`` when loaded, ``slurm_job_submit(job_desc, part_list, submit_uid)`` returns the
error code, ``slurm.log_user(fmt, ...)`` collects ``string.format(fmt, ...)`` for the user.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from advisor.integrations.declaration import DeclarationError, find_declaration
from advisor.integrations.slurm import epilog, prolog
from tests.test_integrations_double import TOKEN, FakeService, silent_server

PLUGIN = Path(prolog.__file__).with_name("job_submit.lua")
PROLOG_SH = Path(prolog.__file__).with_name("prolog.sh")
LUA = shutil.which("lua5.4")

HARNESS = r"""
local messages = {}
slurm = {
  SUCCESS = 0, ERROR = -1,
  log_user = function(fmt, ...) messages[#messages + 1] = string.format(fmt, ...) end,
  log_info = function(fmt, ...) end,
}
local loaded = dofile(arg[1])
assert(loaded == slurm.SUCCESS, "the plugin must return slurm.SUCCESS when loaded")
local job_desc = JOB_DESC
local rc
if arg[2] == "modify" then
  rc = slurm_job_modify(job_desc, {}, {}, 1000)
else
  rc = slurm_job_submit(job_desc, {}, 1000)
end
io.write(tostring(rc), "\n")
for _, m in ipairs(messages) do io.write(m, "\n") end
"""


def _lua_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def run_plugin(tmp_path: Path, job_desc: dict[str, str], hook: str = "submit") -> tuple[int, str]:
    """Run the plugin's hook on ``job_desc`` in lua5.4; the return code and the user's text."""
    if LUA is None:
        pytest.skip("lua5.4 is not installed (apt-get install lua5.4; .ci/run installs it)")
    table = "{" + ", ".join(f"{k} = {_lua_string(v)}" for k, v in job_desc.items()) + "}"
    script = tmp_path / "harness.lua"
    script.write_text(HARNESS.replace("JOB_DESC", table), encoding="utf-8")
    out = subprocess.run(
        [LUA, str(script), str(PLUGIN), hook], capture_output=True, text=True, check=True
    )
    first, _, rest = out.stdout.partition("\n")
    return int(first), rest


GPU = {"tres_per_node": "gres/gpu:8"}

ACCEPTED = [
    {"comment": "advisor:T=2.4,d=0.8"},
    {"extra": "advisor:T=2.4,d=0.8,gpus=8,min_gpus=4,knob=pad:3.0"},
    {"comment": "nightly run advisor:T=2.4,d=0.8,site=north,sites=north|south,gpu=H100 (v2)"},
    {"comment": "advisor:T=2.4,d=0.8", "extra": "advisor:T=2.4,d=0.8"},
    {"comment": "advisor:T=.5,d=0.25,priority=2,knob=fixed"},
]

#: (job's fields, the field the message names, the key it names)
REFUSED = [
    # missing
    ({}, "comment/extra", "T=<s>,d=<duty>"),
    ({"comment": "advisor:T=2.4"}, "comment", "d (compute duty) is missing"),
    ({"extra": "advisor:d=0.8"}, "extra", "T (iteration period [s]) is missing"),
    # malformed
    ({"comment": "advisor:T=abc,d=0.8"}, "comment", "T='abc'"),
    ({"comment": "advisor:T=0x10,d=0.5"}, "comment", "T='0x10'"),
    ({"comment": "advisor:T=2.4;x,d=0.8"}, "comment", "T='2.4;x'"),
    ({"comment": "advisor:T=2.4,d=0.8,colour=red"}, "comment", "unknown key 'colour'"),
    ({"comment": "advisor:T=2.4,T=2.5,d=0.8"}, "comment", "T is declared twice"),
    ({"comment": "advisor:T=2.4,,d=0.8"}, "comment", "is not key=value"),
    ({"extra": "advisor:T=2.4,d=0.8,gpus=8.5"}, "extra", "gpus='8.5'"),
    ({"comment": "advisor:T=2.4,d=0.8,knob=slower"}, "comment", "knob='slower'"),
    ({"comment": "advisor:T=2.4,d=0.8 advisor:T=3,d=0.5"}, "comment", "twice"),
    # out of range
    ({"comment": "advisor:T=2.4,d=1.2"}, "comment", "d=1.2 is out of range"),
    ({"comment": "advisor:T=2.4,d=0"}, "comment", "d=0 is out of range"),
    ({"comment": "advisor:T=0,d=0.8"}, "comment", "T=0 is out of range"),
    ({"extra": "advisor:T=-1,d=0.8"}, "extra", "T=-1 is out of range"),
    ({"comment": "advisor:T=2.4,d=0.8,knob=pad:1.0"}, "comment", "knob=pad:1.0 is out of range"),
    ({"comment": "advisor:T=2.4,d=0.8,gpus=8,min_gpus=9"}, "comment", "min_gpus=9 is out of range"),
    ({"comment": "advisor:T=2.4,d=0.8,gpus=0"}, "comment", "gpus=0 is out of range"),
    # both places
    (
        {"comment": "advisor:T=2.4,d=0.8", "extra": "advisor:T=2.5,d=0.8"},
        "comment/extra",
        "differ",
    ),
    ({"comment": "advisor:T=2.4,d=2", "extra": "advisor:T=2.4,d=0.8"}, "comment", "d=2"),
]


@pytest.mark.parametrize("fields", ACCEPTED)
def test_the_plugin_accepts_a_declaration_in_comment_or_extra(tmp_path, fields):
    rc, text = run_plugin(tmp_path, {**GPU, **fields})
    assert (rc, text) == (0, "")


@pytest.mark.parametrize(("fields", "where", "says"), REFUSED)
def test_the_plugin_refuses_naming_the_field(tmp_path, fields, where, says):
    rc, text = run_plugin(tmp_path, {**GPU, **fields})
    assert rc == -1
    assert text.startswith(f"advisor: job refused: {where}"), text
    assert says in text


def test_the_plugin_refuses_a_declaration_in_node_features(tmp_path):
    rc, text = run_plugin(tmp_path, {**GPU, "features": "advisor:T=2.4,d=0.8"})
    assert rc == -1
    assert "--constraint" in text
    assert "--comment or --extra" in text


def test_a_job_without_gpus_needs_no_declaration_but_one_given_is_checked(tmp_path):
    assert run_plugin(tmp_path, {"comment": "a CPU job"}) == (0, "")
    rc, text = run_plugin(tmp_path, {"comment": "advisor:T=2.4,d=7"})
    assert rc == -1
    assert "d=7 is out of range" in text
    for key in ("tres_per_job", "tres_per_task", "tres_per_socket"):
        assert run_plugin(tmp_path, {key: "gres/gpu:1"})[0] == -1


def test_a_modification_of_the_comment_is_checked_and_others_pass(tmp_path):
    assert run_plugin(tmp_path, {"time_limit": "60"}, hook="modify") == (0, "")
    rc, _ = run_plugin(tmp_path, {"comment": "advisor:T=2.4,d=1.5"}, hook="modify")
    assert rc == -1
    assert run_plugin(tmp_path, {"comment": "advisor:T=2.4,d=0.5"}, hook="modify") == (0, "")


@pytest.mark.parametrize("fields", ACCEPTED)
def test_the_python_reader_accepts_what_the_plugin_accepts(fields):
    decl = find_declaration({"comment": fields.get("comment"), "extra": fields.get("extra")})
    assert decl.iteration_period_s > 0
    assert 0 < decl.duty < 1


@pytest.mark.parametrize(("fields", "where", "says"), [r for r in REFUSED if r[0]])
def test_the_python_reader_refuses_what_the_plugin_refuses(fields, where, says):
    with pytest.raises(DeclarationError) as err:
        find_declaration({"comment": fields.get("comment"), "extra": fields.get("extra")})
    assert err.value.where in where.split("/")
    if "out of range" in says or "missing" in says or "unknown" in says:
        assert says in err.value.message


# ---------------------------------------------------------------- prolog and epilog


def stub_scontrol(tmp_path: Path, show: str, fail_update: bool = False) -> Path:
    """A ``scontrol`` that prints ``show`` for ``show job`` and logs every call's arguments."""
    log = tmp_path / "scontrol.log"
    script = tmp_path / "scontrol"
    update = "exit 1" if fail_update else "exit 0"
    script.write_text(
        "#!/bin/sh\n"
        f'printf "%s\\n" "$*" >> "{log}"\n'
        f'if [ "$1" = show ]; then printf "%s\\n" "{show}"; exit 0; fi\n'
        f"{update}\n",
        encoding="utf-8",
    )
    script.chmod(0o755)
    return script


def slurm_env(url: str, tmp_path: Path, **extra: str) -> dict[str, str]:
    """What slurmctld gives PrologSlurmctld, plus the advisor's settings."""
    env = {
        "SLURM_JOB_ID": "101",
        "SLURM_CLUSTER_NAME": "c1",
        "SLURM_JOB_PARTITION": "gpu",
        "SLURM_JOB_COMMENT": "advisor:T=2.4,d=0.8,gpus=8,knob=pad:3.0",
        "SLURM_JOB_RESTART_COUNT": "0",
        "ADVISOR_URL": url,
        "ADVISOR_TOKEN": TOKEN,
        "ADVISOR_TIMEOUT_S": "0.5",
        "ADVISOR_SITE": "north",
        "ADVISOR_SCONTROL": str(stub_scontrol(tmp_path, "JobId=101 AllocTRES=cpu=64,gres/gpu=16")),
    }
    env.update(extra)
    return env


def run_prolog(env: dict[str, str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    rc = prolog.run(env, stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


def test_prolog_admits_with_the_declared_job_and_the_key(tmp_path):
    with FakeService() as service:
        rc, out, _ = run_prolog(slurm_env(service.url, tmp_path))
        assert rc == 0
        assert "admitted" in out
        (request,) = service.requests
        assert request["authorization"] == f"Bearer {TOKEN}"
        assert request["body"]["idempotency_key"] == "slurm-c1-101"
        assert request["body"]["job"] == {
            "name": "slurm-c1-101",
            "site": "north",
            "gpus": 8,
            "iteration_period_s": 2.4,
            "duty": 0.8,
            "schedule": {"kind": "padding", "max_iteration_period_s": 3.0},
        }
        assert "slurm-c1-101" in service.running


def test_prolog_reads_the_gpu_count_from_scontrol_and_the_site_from_the_partition(tmp_path):
    with FakeService() as service:
        env = slurm_env(
            service.url,
            tmp_path,
            SLURM_JOB_COMMENT="advisor:T=2.4,d=0.8",
            ADVISOR_SITE_MAP="cpu=west,gpu=south",
        )
        assert run_prolog(env)[0] == 0
        job = service.requests[0]["body"]["job"]
        assert (job["gpus"], job["site"]) == (16, "south")
        assert (tmp_path / "scontrol.log").read_text().split("\n")[0] == "show job -o 101"


def test_gpus_from_scontrol_reads_alloc_tres_typed_or_not():
    assert prolog.gpus_from_scontrol("JobId=1 AllocTRES=cpu=8,gres/gpu=4 X=1") == 4
    assert prolog.gpus_from_scontrol("AllocTRES=gres/gpu:a100=2,gres/gpu:h100=6") == 8
    assert prolog.gpus_from_scontrol("AllocTRES= ReqTRES=cpu=1,gres/gpu=3") == 3
    assert prolog.gpus_from_scontrol("AllocTRES=cpu=8,mem=1G") is None
    assert prolog.gpus_from_scontrol("AllocTRES=cpu=8,gres/gpu=x,gres/gpu:h100=2") == 2


def test_prolog_holds_a_deferred_job_with_the_reason(tmp_path):
    def defer(job):
        return "defer", None, None, {"gpus": 4, "text": "run 4 GPUs of 8"}

    with FakeService(defer) as service:
        rc, _, err = run_prolog(slurm_env(service.url, tmp_path))
        assert rc == 1
        assert "deferred: defer by the test double" in err
        assert "the change that would fit: run 4 GPUs of 8" in err
        assert service.running == {}


def test_prolog_applies_a_changed_schedule_to_the_comment(tmp_path):
    def pad(job):
        return "admit_changed", {**job, "iteration_period_s": 3.0, "duty": 0.64}, "pad to 3 s", None

    with FakeService(pad) as service:
        env = slurm_env(service.url, tmp_path, SLURM_JOB_COMMENT="run 7 advisor:T=2.4,d=0.8,gpus=8")
        rc, out, _ = run_prolog(env)
        assert rc == 0
        assert "pad to 3 s" in out
        calls = (tmp_path / "scontrol.log").read_text().splitlines()
        assert calls == ["update JobId=101 Comment=run 7 advisor:T=3,d=0.64,gpus=8"]
        assert "slurm-c1-101" in service.running


def test_prolog_holds_and_releases_when_the_change_cannot_be_applied(tmp_path):
    def smaller(job):
        return "admit_changed", {**job, "gpus": 4}, "run on 4 GPUs", None

    with FakeService(smaller) as service:
        rc, _, err = run_prolog(slurm_env(service.url, tmp_path))
        assert rc == 1
        assert "run on 4 GPUs" in err
        assert [r["method"] for r in service.requests] == ["POST", "DELETE"]
        assert service.running == {}

    def pad(job):
        return "admit_changed", {**job, "iteration_period_s": 3.0, "duty": 0.64}, "pad", None

    with FakeService(pad) as service:
        env = slurm_env(service.url, tmp_path)
        env["ADVISOR_SCONTROL"] = str(stub_scontrol(tmp_path, "", fail_update=True))
        rc, _, err = run_prolog(env)
        assert rc == 1
        assert "could not be updated" in err
        assert service.running == {}


def test_prolog_without_an_answer_holds_by_default_and_admits_if_told(tmp_path):
    with silent_server() as url:
        rc, _, err = run_prolog(slurm_env(url, tmp_path))
        assert rc == 1
        assert "ADVISOR_ON_NO_ANSWER=hold" in err
        assert "did not answer" in err
        rc, out, _ = run_prolog(slurm_env(url, tmp_path, ADVISOR_ON_NO_ANSWER="admit"))
        assert rc == 0
        assert "unscreened" in out
    # nothing listens at all: unreachable is no answer too
    with silent_server() as url:
        pass
    assert run_prolog(slurm_env(url, tmp_path))[0] == 1


def test_prolog_asks_again_after_a_requeue_and_replays_otherwise(tmp_path):
    def defer(job):
        return "defer", None, None, None

    with FakeService(defer) as service:
        env = slurm_env(service.url, tmp_path)
        assert run_prolog(env)[0] == 1
        assert run_prolog(env)[0] == 1
        service.decide = lambda job: ("admit", job, None, None)
        assert run_prolog(env)[0] == 1  # the same key: the same (deferred) decision
        assert run_prolog({**env, "SLURM_JOB_RESTART_COUNT": "1"})[0] == 0
        keys = [r["body"]["idempotency_key"] for r in service.requests]
        assert keys == ["slurm-c1-101"] * 3 + ["slurm-c1-101-r1"]


def test_prolog_treats_a_name_already_running_as_started(tmp_path):
    with FakeService() as service:
        env = slurm_env(service.url, tmp_path)
        assert run_prolog(env)[0] == 0
        rc, out, _ = run_prolog({**env, "SLURM_JOB_RESTART_COUNT": "2"})
        assert rc == 0
        assert "already runs" in out


def test_prolog_bad_declaration_bad_token_and_no_declaration(tmp_path):
    with FakeService() as service:
        rc, _, err = run_prolog(
            slurm_env(service.url, tmp_path, SLURM_JOB_COMMENT="advisor:T=x,d=0.5")
        )
        assert rc == 1
        assert "T='x'" in err
        rc, _, err = run_prolog(slurm_env(service.url, tmp_path, ADVISOR_TOKEN="wrong"))
        assert rc == 1
        assert "401" in err
        rc, out, _ = run_prolog(slurm_env(service.url, tmp_path, SLURM_JOB_COMMENT="cpu only"))
        assert rc == 0
        assert "unscreened" in out
        assert len(service.requests) == 1  # only the bad token's request reached the service
        env = slurm_env(service.url, tmp_path, ADVISOR_TIMEOUT_S="soon")
        rc, _, err = run_prolog(env)
        assert rc == 2
        assert "ADVISOR_TIMEOUT_S='soon'" in err


def run_epilog(env: dict[str, str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    rc = epilog.run(env, stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


def test_epilog_releases_the_job_and_an_unknown_one_is_no_error(tmp_path):
    with FakeService() as service:
        env = slurm_env(service.url, tmp_path)
        assert run_prolog(env)[0] == 0
        rc, out, _ = run_epilog(env)
        assert (rc, service.running) == (0, {})
        assert "released" in out
        assert service.requests[-1]["path"] == "/v1/jobs/slurm-c1-101"
        rc, out, _ = run_epilog(env)
        assert rc == 0
        assert "nothing to release" in out


def test_epilog_without_an_answer_retries_then_says_how_to_release(tmp_path):
    with silent_server() as url:
        env = slurm_env(url, tmp_path, ADVISOR_TIMEOUT_S="0.2", ADVISOR_RELEASE_TRIES="2")
        rc, _, err = run_epilog(env)
    assert rc == 1
    assert "NOT released" in err
    assert f"curl -X DELETE -H 'Authorization: Bearer ...' {url}/v1/jobs/slurm-c1-101" in err
    assert TOKEN not in err


def test_the_shell_wrapper_runs_the_prolog_with_its_settings_file(tmp_path):
    with FakeService() as service:
        settings = tmp_path / "advisor.env"
        settings.write_text(
            f"ADVISOR_URL={service.url}\nADVISOR_TOKEN={TOKEN}\nADVISOR_SITE=north\n",
            encoding="utf-8",
        )
        env = {
            k: v
            for k, v in slurm_env("unused", tmp_path).items()
            if not k.startswith("ADVISOR_") or k == "ADVISOR_SCONTROL"
        }
        env.update(
            ADVISOR_ENV=str(settings),
            ADVISOR_PYTHON=sys.executable,
            PYTHONPATH=os.pathsep.join(p for p in sys.path if p),
        )
        done = subprocess.run(
            ["/bin/sh", str(PROLOG_SH)], env=env, capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        assert "admitted" in done.stdout
        assert service.requests[0]["body"]["job"]["site"] == "north"


def test_settings_from_the_environment_and_their_errors(tmp_path):
    from advisor.integrations.client import Settings

    token = tmp_path / "token"
    token.write_text("secret-token\n", encoding="utf-8")
    env = {"ADVISOR_URL": "https://a:8750", "ADVISOR_TOKEN_FILE": str(token)}
    settings = Settings.from_env(env)
    assert (settings.token, settings.timeout_s, settings.on_no_answer) == (
        "secret-token",
        5.0,
        "hold",
    )
    with pytest.raises(ValueError, match="ADVISOR_URL is not set"):
        Settings.from_env({})
    with pytest.raises(ValueError, match="ADVISOR_ON_NO_ANSWER='maybe'"):
        Settings.from_env({**env, "ADVISOR_ON_NO_ANSWER": "maybe"})
    with pytest.raises(ValueError, match="ADVISOR_TIMEOUT_S='-1'"):
        Settings.from_env({**env, "ADVISOR_TIMEOUT_S": "-1"})
    assert "secret-token" not in repr(settings)  # a logged Settings shows no token
