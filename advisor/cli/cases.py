"""``advisor cases``: the packaged cases and traces."""

from __future__ import annotations


def cases_command() -> None:
    """List the packaged cases and the packaged power traces, each by name and file.

    A command that takes a case (CASE, --case) takes a packaged case's name; advisor verify
    takes a packaged trace's name for its TRACE.
    """
    from ..case import packaged_cases
    from ..telemetry import packaged_traces

    for title, files in (
        ("Packaged cases (CASE, --case):", packaged_cases()),
        ("Packaged power traces (TRACE of advisor verify):", packaged_traces()),
    ):
        print(title)
        width = max((len(name) for name in files), default=0)
        for name, path in files.items():
            print(f"  {name:<{width}}  {path}")
        if not files:
            print("  none")
