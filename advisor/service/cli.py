"""The ``advisor serve`` commands (a thin skin over :mod:`advisor.service`).

::

    advisor serve CASE [--db URL] [--host 127.0.0.1] [--port 8750] [--tls-cert F --tls-key F]
                       [--workers N] [--keep-alive S] [--private] [--k8s-webhook-open]
                       [--access-log]
    advisor serve token create --role R [--name N] [--db URL]
    advisor serve export --csv FILE [--since ISO] [--db URL]

:data:`serve_app` is a typer app whose first argument is either a subcommand's name or the CASE
(the group's parser puts the hidden ``run`` command before a CASE), registered by the main
command as ``advisor serve``.
"""

from __future__ import annotations

import enum
import os
import sys
from pathlib import Path
from typing import Annotated

import click
import typer
from typer.core import TyperCommand, TyperGroup

from ..cli.common import handles_bad_input
from ..errors import CaseError

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "serve_app"]

#: Where the service listens unless ``--host`` says otherwise: this machine only.
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8750


class _CaseOrCommand(TyperGroup):
    """A group whose first argument is a subcommand's name or else the CASE of ``run``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ctx.help_option_names:
            args = ["run", *args]
        return super().parse_args(ctx, args)


class _RunCommand(TyperCommand):
    """``advisor serve CASE``: the hidden ``run`` command's usage line names the group only."""

    def format_usage(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        path = ctx.parent.command_path if ctx.parent is not None else ctx.command_path
        formatter.write_usage(path, " ".join(self.collect_usage_pieces(ctx)))


serve_app = typer.Typer(
    cls=_CaseOrCommand,
    name="serve",
    help="The admission service: schedulers ask it before a job starts.\n\n"
    "advisor serve CASE [--db URL] [--host H] [--port P]: serve the case's grid (its jobs are "
    "not the running fleet). advisor serve token create --role R: a bearer token. "
    "advisor serve export --csv FILE: the decisions for the compliance file.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)
token_app = typer.Typer(
    help="Bearer tokens (stored hashed; shown once).",
    no_args_is_help=True,
    rich_markup_mode=None,
)
serve_app.add_typer(token_app, name="token")

DbOption = Annotated[
    str,
    typer.Option(
        "--db",
        help="SQLAlchemy URL of the database: sqlite:///FILE (default: advisor-serve.db in the "
        "working directory) or postgresql+psycopg://USER@HOST/DB.",
    ),
]


class Role(str, enum.Enum):
    viewer = "viewer"
    scheduler = "scheduler"
    admin = "admin"


def _database(url: str):
    """The database of ``--db``, migrated to the head revision."""
    from sqlalchemy.exc import ArgumentError, OperationalError

    from . import migrations
    from .db import Database

    try:
        db = Database(url)
        migrations.upgrade(db.engine)
    except (ArgumentError, ValueError) as err:  # a bad URL, or the migration lock not had
        raise CaseError.single("--db", "", str(err), _shown(url)) from None
    except OperationalError as err:
        why = str(err.orig).splitlines()[0]
        shown = _shown(url)  # without its password
        raise CaseError.single("--db", "", f"cannot open the database: {why}", shown) from None
    return db


def _default_db() -> str:
    from .db import DEFAULT_DB_URL

    return DEFAULT_DB_URL


@serve_app.command("run", hidden=True, cls=_RunCommand)
@handles_bad_input
def run(
    case: Annotated[
        str,
        typer.Argument(metavar="CASE", help="Case file or packaged case name: grid and sites."),
    ],
    db: DbOption = "",
    host: Annotated[
        str, typer.Option(help="Address to listen on (another than 127.0.0.1 exposes it).")
    ] = DEFAULT_HOST,
    port: Annotated[int, typer.Option(help="Port to listen on.", min=1, max=65535)] = DEFAULT_PORT,
    tls_cert: Annotated[
        Path | None, typer.Option(help="TLS certificate (PEM); with --tls-key, serve HTTPS.")
    ] = None,
    tls_key: Annotated[Path | None, typer.Option(help="TLS private key (PEM).")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes (uvicorn).", min=1)] = 1,
    keep_alive: Annotated[
        int,
        typer.Option(
            help="Seconds an idle connection is kept open; behind a load balancer, more than "
            "its idle timeout.",
            min=1,
        ),
    ] = 5,
    private: Annotated[
        bool, typer.Option(help="The status page at / asks for a viewer token too.")
    ] = False,
    k8s_webhook_open: Annotated[
        bool, typer.Option(help="The Kubernetes webhooks take requests without a token.")
    ] = False,
    access_log: Annotated[
        bool,
        typer.Option(
            help="Log every request (uvicorn's access log). Off by default: each decision is "
            "logged once and recorded in the audit."
        ),
    ] = False,
) -> None:
    """Serve CASE's grid: admissions, releases, the fleet, the audit."""
    import uvicorn

    from ..case import load_case
    from . import app as service_app

    db = db or _default_db()
    if (tls_cert is None) != (tls_key is None):
        given = "--tls-cert" if tls_cert is not None else "--tls-key"
        raise CaseError.single(given, "", "needs both --tls-cert and --tls-key", str(tls_cert))
    for flag, path in (("--tls-cert", tls_cert), ("--tls-key", tls_key)):
        if path is not None and not path.is_file():
            raise CaseError.single(flag, "", "no such file", str(path))
    loaded = load_case(case)
    database = _database(db)
    with database.read() as s:  # the running jobs still fit this case (before any worker)
        from .admit import running_rows

        service_app._check_running(loaded, [row.job for row in running_rows(s)])
    database.dispose()
    source = Path(case)
    os.environ[service_app.ENV_CASE] = str(source.resolve()) if source.is_file() else case
    os.environ[service_app.ENV_DB] = db
    os.environ[service_app.ENV_PRIVATE] = "1" if private else ""
    os.environ[service_app.ENV_K8S_OPEN] = "1" if k8s_webhook_open else ""
    scheme = "https" if tls_cert else "http"
    print(f"advisor serve: case {loaded.name!r}, database {_shown(db)}", file=sys.stderr)
    print(f"advisor serve: {scheme}://{host}:{port}/ (API docs at /docs)", file=sys.stderr)
    if host not in ("127.0.0.1", "localhost", "::1"):
        print(f"advisor serve: listening on {host}, not only this machine", file=sys.stderr)
    uvicorn.run(
        "advisor.service.app:app_from_env",
        factory=True,
        host=host,
        port=port,
        workers=workers,
        timeout_keep_alive=keep_alive,
        access_log=access_log,
        ssl_certfile=str(tls_cert) if tls_cert else None,
        ssl_keyfile=str(tls_key) if tls_key else None,
    )


def _shown(url: str) -> str:
    """A database URL without its password."""
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


@token_app.command("create")
@handles_bad_input
def token_create(
    role: Annotated[Role, typer.Option(help="viewer reads; scheduler admits; admin all.")],
    name: Annotated[
        str | None, typer.Option(help="Who holds it (recorded with each decision).")
    ] = None,
    db: DbOption = "",
) -> None:
    """Create a bearer token and print it, the one time it is shown (it is stored hashed)."""
    from .auth import create_token

    database = _database(db or _default_db())
    with database.write() as s:
        token = create_token(s, role.value, name)
    database.dispose()
    print(token)
    print(
        f"token for {name or role.value!r} (role {role.value}); shown once, stored hashed",
        file=sys.stderr,
    )


@serve_app.command("export")
@handles_bad_input
def export(
    csv: Annotated[Path, typer.Option("--csv", help="CSV file to write (whole or not at all).")],
    since: Annotated[
        str | None, typer.Option(help="Only decisions at or after this ISO 8601 time (UTC).")
    ] = None,
    db: DbOption = "",
) -> None:
    """Export the decisions (inputs, case hash, version, margins, actor) as CSV."""
    from . import audit

    when = audit.parse_since(since, "--since")
    database = _database(db or _default_db())
    with database.read() as s:
        n = audit.export_csv(s, csv, when)
    database.dispose()
    print(f"{n} decision{'' if n == 1 else 's'} written to {csv}", file=sys.stderr)
