"""The exceptions of coopsim (the native module raises these same classes)."""

from __future__ import annotations


class CoopsimError(Exception):
    """Base class of every error coopsim raises on purpose."""


class ScenarioError(CoopsimError, ValueError):
    """A scenario (or sweep, or override) that the core refuses.

    ``str(e)`` is the CLI's message: one ``field: problem`` line per error.

    Attributes:
        field: the JSON pointer (RFC 6901) of the first offending field, e.g.
            ``"/object/mass"`` ("" for the whole document).
        errors: every error as ``(field, problem)`` pairs.
    """

    def __init__(self, message: str, field: str = "", errors=None):
        super().__init__(message)
        self.message = message
        self.field = field
        self.errors = [tuple(e) for e in (errors or [(field, message)])]


class SimulationError(CoopsimError, RuntimeError):
    """A run that failed: a singular chain, a divergence, or a control law that raised or
    returned torques of the wrong shape or not finite.

    Attributes:
        t: the simulated time [s] the failure names.
        When a Python law raised, its exception is ``__cause__``.
    """

    def __init__(self, message: str, t: float = float("nan")):
        super().__init__(message)
        self.message = message
        self.t = t


class ProblemError(CoopsimError):
    """A problem response (RFC 9457) of the coopsim job service.

    Attributes:
        status: the HTTP status (e.g. 422).
        type: the problem type URI (e.g. ``/problems/invalid-scenario``).
        title, detail: the problem's words.
        errors: the field errors, a list of ``{"field": pointer, "problem": text}``.
        body: the whole problem document (a dict), or the raw text when it was not JSON.
    """

    def __init__(self, status: int, body):
        self.status = status
        self.body = body
        doc = body if isinstance(body, dict) else {}
        self.type = doc.get("type", "about:blank")
        self.title = doc.get("title", "")
        self.detail = doc.get("detail", "" if isinstance(body, dict) else str(body))
        self.errors = doc.get("errors", []) or []
        lines = [f"{status} {self.title}".strip() + (f": {self.detail}" if self.detail else "")]
        for e in self.errors:
            if isinstance(e, dict):
                lines.append(f"  {e.get('field', '')}: {e.get('problem', e)}")
        super().__init__("\n".join(lines))
