"""``advisor serve``: the admission service schedulers ask before a job starts (extra
``advisor[serve]``).

The running fleet, the tokens and the audit of every decision live in a database through
SQLAlchemy (an SQLite file by default, PostgreSQL by URL), its schema migrated by Alembic at
start-up. The web stack (FastAPI, uvicorn, SQLAlchemy, Alembic, prometheus-client) is imported
only inside this package, so the rest of ``advisor`` imports without it.

Modules: :mod:`.db` (tables, engine, the fleet lock), :mod:`.auth` (tokens and roles),
:mod:`.admit` (a decision inside one transaction), :mod:`.audit` (the decisions' record and its
CSV), :mod:`.metrics` (Prometheus), :mod:`.status` (the page at ``/``), :mod:`.app` (the FastAPI
application), :mod:`.cli` (the ``advisor serve`` commands).
"""
