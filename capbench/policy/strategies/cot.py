"""`cot`: one call that reasons first (objects, spatial relations, plan), then writes code.

The answer's last fenced code block is the program; everything before it is the
reasoning, kept in the trace. There is no repair and no nested LMP: the point of the
strategy is what a single deliberate answer achieves. In a `capbench chat` session the
earlier exchanges come first, as chat turns (instruction, then the code that ran). The
query shows the scene as its `observation` says: the object list, the top view, or both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from capbench.llm.base import EpisodeLLM, ModelSettings
from capbench.policy.answers import split_reasoning
from capbench.policy.base import Brief, Exchange, PolicyResult, history_messages
from capbench.policy.lmp import load_prompt, open_session, role_header, scene_context
from capbench.policy.observation import OBJECT_LIST, Observation

if TYPE_CHECKING:
    from capbench.policy.api import RobotAPI

CALLER = "cot"


def user_message(objects_line: str, instruction: str) -> str:
    """The query in CaP's format: the scene's objects (when listed), then the instruction
    as a comment."""
    return f"{objects_line}\n# {instruction}." if objects_line else f"# {instruction}."


@dataclass(frozen=True)
class CotStrategy:
    """A single chain-of-thought answer: reasoning, then the whole program."""

    settings: ModelSettings
    system: str
    time_limit_s: float | None
    name: str = "cot"
    history: tuple[Exchange, ...] = ()
    observation: Observation = OBJECT_LIST

    @classmethod
    def from_prompts(cls, settings: ModelSettings, prompt_dir: Path,
                     time_limit_s: float | None, *, api_doc: bool = True,
                     observation: Observation = OBJECT_LIST) -> CotStrategy:
        system = role_header(f"cot/{CALLER}") + load_prompt(prompt_dir, "cot/system.txt",
                                                             api_doc=api_doc)
        return cls(settings=settings, system=system, time_limit_s=time_limit_s,
                   observation=observation)

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        namespace = api.namespace()
        session = open_session(self.name, llm, self.settings, self.time_limit_s, namespace)
        objects = scene_context(namespace) if self.observation.lists_objects else ""
        query = {"role": "user", "content": user_message(objects, brief.instruction)}
        messages = [
            {"role": "system", "content": self.system},
            *history_messages(self.history),
            self.observation.show(query, api),
        ]
        answer = session.ask(CALLER, messages).content or ""
        reasoning, code = split_reasoning(answer)
        session.note("note", CALLER, reasoning=reasoning)
        if not code.strip():
            error = "the answer held no code block"
            session.note("sandbox_error", CALLER, status="code_error", error=error)
            return PolicyResult(status="code_error", code=None, error=error,
                                trace=session.trace)
        result = session.run_code(CALLER, code)
        return session.policy_result(code, result)
