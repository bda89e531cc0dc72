"""The service's schema migrations (Alembic), run by :func:`upgrade` at start-up.

They live inside the package, so an installed wheel migrates its database without an
``alembic.ini``: the configuration is built here, in code.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy.engine import Engine

__all__ = ["config", "current_revision", "head_revision", "upgrade"]

HERE = Path(__file__).resolve().parent


def config(engine: Engine) -> Config:
    """An Alembic configuration of these migrations on ``engine`` (no ini file)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(HERE))
    cfg.attributes["engine"] = engine
    return cfg


def upgrade(engine: Engine) -> None:
    """Migrate the database of ``engine`` to the head revision (nothing to do when there)."""
    command.upgrade(config(engine), "head")


def head_revision(engine: Engine) -> str | None:
    """The newest revision of these migrations."""
    return ScriptDirectory.from_config(config(engine)).get_current_head()


def current_revision(engine: Engine) -> str | None:
    """The revision the database is at (None: never migrated)."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()
