"""One root error and narrow subclasses, each raised for one kind of user-actionable problem.

The CLI catches `CapbenchError`, prints its message through rich without a traceback and
exits with `exit_code`.
"""

from __future__ import annotations

from typing import Any, Literal


class CapbenchError(Exception):
    """Root of every error capbench raises on purpose."""

    exit_code: int = 1


class ConfigError(CapbenchError):
    """Raised when an experiment config (or a --set override) is invalid."""

    exit_code = 2


class SceneError(CapbenchError):
    """Raised when a scene cannot be built (e.g. objects cannot be placed apart)."""


class UnknownObjectError(CapbenchError, KeyError):
    """Raised when code names an object that is not in the scene; the message lists them."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class WorkspaceError(CapbenchError, ValueError):
    """Raised when an action targets a point outside the reachable workspace."""


class ActionBudgetError(CapbenchError):
    """Raised when generated code exceeds the per-episode robot action budget."""


class LLMError(CapbenchError):
    """Raised when a model call fails for good (after retries, or not retryable)."""


class ReplayMissError(LLMError):
    """Raised when a replay cassette holds no answer for a request."""


class SandboxRejection(CapbenchError):
    """Raised when model-written code is refused before it runs (forbidden construct)."""


class RunError(CapbenchError):
    """Raised when a run cannot start or continue (bad output dir, resume mismatch)."""


class LLMRequestRefused(LLMError):
    """Raised when the provider refuses a request as malformed or too large (400, 422,
    context window): the request's fault, never retried."""


class PolicyFailure(CapbenchError):
    """Raised when the policy itself ended its episode: `status` (code_error or timeout) is
    the outcome, `reason` why; the strategy attaches the running code and its trace."""

    def __init__(self, status: Literal["code_error", "timeout"], reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason
        self.code: str | None = None  # the code that was running, set by the strategy
        self.trace: list[Any] = []  # the strategy's trace up to the failure


class CodeProcessFailure(PolicyFailure):
    """Raised when an episode's code process is killed or dies: the budget ran out, it
    crashed, or it broke the protocol."""


class ModelUseLimit(PolicyFailure):
    """Raised instead of a model call (or an fgen level's new functions) past the episode's
    own limits: calls, tokens, USD, functions per fgen level. The policy's failure, recorded
    with everything it used so far (failure kind `model_limit`); never caught by model code,
    since it ends the episode even when raised inside a nested LMP."""

    def __init__(self, reason: str) -> None:
        super().__init__("code_error", reason)


class BudgetExhausted(LLMError):
    """Raised by the LLM gateway instead of a call that would take the run past its budget.

    The episode it ends is recorded with what it spent and failure kind `budget`; a
    resume runs it again.
    """


class LLMAuthError(LLMError):
    """Raised when the provider rejects the key (HTTP 401 or 403): no later call can do
    better, so the run's circuit breaker opens at once."""


class CircuitOpen(LLMError):
    """Raised by the LLM gateway instead of every call once the run's circuit breaker has
    opened (calls kept failing, or the key was rejected).

    The episode it ends is recorded with what it spent and failure kind `circuit_breaker`;
    a resume runs it again.
    """


class OverwriteError(CapbenchError):
    """Raised when a command would replace files that exist and was not told to (--force)."""
