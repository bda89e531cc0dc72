"""The schedulers' client of ``advisor serve``: admit, release, and what to do without an answer.

The contract (issue 19): ``POST /v1/admissions`` with ``{"idempotency_key", "job"}`` answers a
decision whose ``outcome`` is ``admit``, ``admit_changed`` or ``defer``; ``DELETE
/v1/jobs/{job_id}`` releases a job (404 when unknown). Every call has a timeout; a service that
does not answer in time (or cannot be reached, or fails with a 5xx) raises :class:`NoAnswer`,
and each integration then applies its :data:`NoAnswerPolicy`: ``"hold"`` (the default: the job
is not started and the reason says why) or ``"admit"`` (the job starts unscreened, and the
reason says so). A 4xx answer (bad token, bad request, name in use) raises
:class:`ServiceRefused`, which the integrations treat as a hold too: nothing was screened.

Settings come from arguments or, for the Slurm scripts, the environment: ``ADVISOR_URL``,
``ADVISOR_TOKEN`` or ``ADVISOR_TOKEN_FILE`` (the scheduler role's bearer token; never logged),
``ADVISOR_TIMEOUT_S`` (default 5 s), ``ADVISOR_ON_NO_ANSWER`` (``hold`` or ``admit``),
``ADVISOR_CA`` (a CA bundle to verify the service's certificate against).
"""

from __future__ import annotations

import json
import os
import ssl
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal
from urllib.parse import quote

import httpx

__all__ = [
    "DEFAULT_TIMEOUT_S",
    "AdvisorClient",
    "NoAnswer",
    "NoAnswerPolicy",
    "ServiceRefused",
    "Settings",
    "change_text",
]

#: What an integration does when the service does not answer: hold the job, or admit it.
NoAnswerPolicy = Literal["hold", "admit"]

#: Default timeout of one call to the service [s].
DEFAULT_TIMEOUT_S = 5.0


def change_text(change: Any) -> str:
    """A deferred decision's ``change`` in words: its ``text`` (the service's wording, e.g.
    ``run 16,992 GPUs of 450,000``), else its JSON; ``""`` for none."""
    if not change:
        return ""
    if isinstance(change, Mapping) and isinstance(change.get("text"), str):
        return change["text"]
    return json.dumps(change)


class NoAnswer(RuntimeError):
    """The service did not answer in time, could not be reached, or failed (5xx)."""


class ServiceRefused(RuntimeError):
    """The service answered 4xx (401, 403, 409, 422...): ``status`` and its ``detail``."""

    def __init__(self, status: int, detail: Any) -> None:
        super().__init__(f"the advisor service refused the request ({status}): {detail}")
        self.status = status
        self.detail = detail


@dataclass(frozen=True)
class Settings:
    """Where the service is and how to ask it.

    Attributes
    ----------
    url : str
        Base URL of ``advisor serve`` (``https://advisor.example:8750``).
    token : str or None
        Bearer token of the scheduler role.
    timeout_s : float
        Timeout of each call [s] (connect, read, write and pool alike).
    on_no_answer : {"hold", "admit"}
        The policy when the service does not answer.
    verify : bool or str
        Verify the service's TLS certificate (a CA bundle's path, or True for the system's).
    """

    url: str
    token: str | None = field(default=None, repr=False)  # never in a log line
    timeout_s: float = DEFAULT_TIMEOUT_S
    on_no_answer: NoAnswerPolicy = "hold"
    verify: bool | str = True

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Settings:
        """Settings from ``ADVISOR_*`` environment variables (see the module's docstring).

        Raises
        ------
        ValueError
            ``ADVISOR_URL`` missing, or a timeout or policy that is not one.
        """
        env = os.environ if env is None else env
        url = env.get("ADVISOR_URL", "")
        if not url:
            msg = "ADVISOR_URL is not set (the advisor service's base URL)"
            raise ValueError(msg)
        token = env.get("ADVISOR_TOKEN") or None
        token_file = env.get("ADVISOR_TOKEN_FILE")
        if token is None and token_file:
            token = Path(token_file).read_text(encoding="utf-8").strip()
        text = env.get("ADVISOR_TIMEOUT_S", str(DEFAULT_TIMEOUT_S))
        try:
            timeout_s = float(text)
        except ValueError:
            timeout_s = -1.0
        if not timeout_s > 0:
            msg = f"ADVISOR_TIMEOUT_S={text!r} is not a positive number of seconds"
            raise ValueError(msg)
        policy = env.get("ADVISOR_ON_NO_ANSWER", "hold")
        if policy not in ("hold", "admit"):
            msg = f"ADVISOR_ON_NO_ANSWER={policy!r} is not 'hold' or 'admit'"
            raise ValueError(msg)
        verify: bool | str = env.get("ADVISOR_CA") or True
        return cls(url, token, timeout_s, policy, verify)  # type: ignore[arg-type]


class AdvisorClient:
    """Calls of the service's scheduler role, each within ``settings.timeout_s``.

    Parameters
    ----------
    settings : Settings
        URL, token, timeout [s], TLS verification.
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        headers = {"Accept": "application/json"}
        if settings.token:
            headers["Authorization"] = f"Bearer {settings.token}"
        verify: bool | ssl.SSLContext = settings.verify is not False
        if isinstance(settings.verify, str):
            verify = ssl.create_default_context(cafile=settings.verify)
        self._http = httpx.Client(
            base_url=settings.url.rstrip("/"),
            headers=headers,
            timeout=httpx.Timeout(settings.timeout_s),
            verify=verify,
        )

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> AdvisorClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: str, path: str, body: Any = None) -> httpx.Response:
        try:
            response = self._http.request(method, path, json=body)
        except httpx.TimeoutException as exc:
            msg = (
                f"the advisor service at {self.settings.url} did not answer {method} {path} "
                f"within {self.settings.timeout_s:g} s"
            )
            raise NoAnswer(msg) from exc
        except httpx.TransportError as exc:
            msg = f"the advisor service at {self.settings.url} could not be reached: {exc}"
            raise NoAnswer(msg) from exc
        if response.status_code >= 500:
            msg = (
                f"the advisor service failed {method} {path} with {response.status_code}: "
                f"{response.text[:300]}"
            )
            raise NoAnswer(msg)
        return response

    @staticmethod
    def _detail(response: httpx.Response) -> Any:
        try:
            return response.json().get("detail", response.text)
        except (ValueError, AttributeError):
            return response.text

    def admit(self, job: Mapping[str, Any], idempotency_key: str) -> dict[str, Any]:
        """``POST /v1/admissions``: the decision for ``job`` (a case-file job), asked under
        ``idempotency_key`` (the argument order of the webhooks' ``admit(job, key)``).

        Returns
        -------
        dict
            The decision's JSON (``outcome``, ``job``, ``instruction``, ``reason``...).

        Raises
        ------
        NoAnswer
            Timeout, unreachable, 5xx.
        ServiceRefused
            4xx, with the service's ``detail``.
        """
        body = {"idempotency_key": idempotency_key, "job": dict(job)}
        response = self._call("POST", "/v1/admissions", body)
        if response.status_code != 200:
            raise ServiceRefused(response.status_code, self._detail(response))
        return response.json()

    def release(self, job_id: str) -> bool:
        """``DELETE /v1/jobs/{job_id}`` (the id percent-encoded, ``/`` included).

        Returns
        -------
        bool
            True when released, False when the service did not know the job (404).
        """
        response = self._call("DELETE", f"/v1/jobs/{quote(job_id, safe='')}")
        if response.status_code == 404:
            return False
        if response.status_code != 200:
            raise ServiceRefused(response.status_code, self._detail(response))
        return True
