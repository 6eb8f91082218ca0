"""`oracle`: the task suite's own program for each template, run through the same API.

It validates the simulator, the robot API, the sandbox and the checkers together, and
it is the upper bound of every other strategy. Unlike them it is handed the episode's
template and attributes (`Brief.key`: its registration says `reads_template`), never its
goal state, to pick its program.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from capbench.core.errors import CodeProcessFailure, ConfigError
from capbench.isolation.code_process import open_code
from capbench.llm.base import EpisodeLLM
from capbench.policy.base import Brief, PolicyResult
from capbench.results.observe import TraceLog
from capbench.results.record import TraceEvent
from capbench.tasks import get_template

if TYPE_CHECKING:
    from capbench.policy.api import RobotAPI


def run_scripted(name: str, code: str, api: RobotAPI, time_limit_s: float | None) -> PolicyResult:
    """Run a program written without a model (the oracle's, a baseline's) in the sandbox."""
    trace = TraceLog([TraceEvent(kind="code", name=name, detail={"code": code})])
    runner = open_code(api.namespace(), time_limit_s)
    try:
        result = runner.run(code, names=runner.functions)
    except CodeProcessFailure as exc:
        trace.append(TraceEvent(kind="sandbox_error", name=name,
                                detail={"status": exc.status, "error": exc.reason}))
        return PolicyResult(status=exc.status, code=code, error=exc.reason, trace=trace)
    finally:
        runner.close()
    if result.status != "completed":
        trace.append(TraceEvent(kind="sandbox_error", name=name,
                                detail={"status": result.status, "error": result.error}))
    return PolicyResult(status=result.status, code=code, error=result.error, trace=trace)


@dataclass(frozen=True)
class OracleStrategy:
    """Scripted code per template; needs no model."""

    time_limit_s: float | None = None
    name: str = "oracle"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        if brief.key is None:
            raise ConfigError("the oracle was handed no template key: build its brief with "
                              "reads_template (its registration says so)")
        code = get_template(brief.key.template).program(brief.key.attributes)
        return run_scripted(self.name, code, api, self.time_limit_s)
