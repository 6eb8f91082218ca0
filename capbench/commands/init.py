"""`capbench init [DIR]`: a starter set of configs, for a checkout or an installed wheel.

The demo (with its cassette beside it, so it runs offline from anywhere), a Fig. 2 and a
Table VI config for the model given by `--model`, and a local-server example. Every file
is commented, validates as written, and is never overwritten without `--force`.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from capbench.core.errors import CapbenchError, OverwriteError

ORDER = 5
app = typer.Typer()
console = Console()

DEMO_CASSETTE = "demo_cassette.jsonl"
PROVIDER_KEYS = {"openai": "OPENAI_API_KEY", "anthropic": "ANTHROPIC_API_KEY",
                 "gemini": "GEMINI_API_KEY", "mistral": "MISTRAL_API_KEY",
                 "groq": "GROQ_API_KEY", "deepseek": "DEEPSEEK_API_KEY"}


@dataclass(frozen=True)
class Starter:
    """One file of the starter set and what it is for."""

    name: str
    text: str
    purpose: str


def slug(model: str) -> str:
    """A run-name-safe short form of a model string: 'openai/gpt-4o' -> 'gpt-4o'."""
    tail = model.rstrip("/").rsplit("/", 1)[-1]
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "-", tail).strip("-._")
    return cleaned or "model"


def _key_note(model: str) -> str:
    provider = model.split("/", 1)[0] if "/" in model else "openai"
    key = PROVIDER_KEYS.get(provider)
    return (f"Needs {key} in the environment." if key else
            "Needs the key your provider reads from the environment (see litellm's docs).")


_LIVE_LLM = """\
llm:
  backend: litellm
  model: {model}
  temperature: 0.0
  max_tokens: 1024
  # Every call is cached here, so a repeated or resumed run pays for no call twice.
  # Relative paths resolve against this file.
  cassette: cassettes/{name}.jsonl
  cassette_mode: cache
"""

_STRATEGY = """\
strategy:
  name: {strategy}
  options:
    # A runaway program ends as `timeout`, its code and trace kept; model calls made from
    # inside the code count, so leave room. episode_time_limit_s below is the backstop.
    time_limit_s: 300
"""


def starters(model: str) -> list[Starter]:
    """The starter set for `model` (a litellm model string)."""
    quoted = json.dumps(model)  # a YAML scalar, whatever the model string holds
    short = slug(model)
    fig2, table6 = f"fig2_multi_agent_{short}", f"table6_cap_{short}"
    demo = f"""\
# The offline demo: no key, no network. The multi-agent chain of "Improving LLM code
# generated policies using Multi-Agent Reasoning Frameworks" on its six Fig. 2 cells,
# answered from a cassette recorded from capbench's `scripted` stand-in model, which
# writes the task suite's own programs. It is not a real model: expect 100 %.
#   capbench run demo.yaml && capbench report results/demo
name: demo
strategy:
  name: multi_agent
llm:
  backend: replay          # answers only from the cassette; a miss is an error
  model: scripted
  cassette: {DEMO_CASSETTE}   # beside this file
tasks:
  suite: fig2
  episodes_per_cell: 5
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120
"""
    fig2_text = f"""\
# The multi-agent paper's Fig. 2 (its six hardest cells, 15 episodes each), with its
# multi-agent chain on {model}.
# For the paper's Baseline column, set strategy.name to cap (and name to another name).
# {_key_note(model)}
#   capbench run {fig2}.yaml && capbench report results/{fig2}
name: {fig2}
{_STRATEGY.format(strategy="multi_agent")}{_LIVE_LLM.format(model=quoted, name=fig2)}\
tasks:
  suite: fig2
  episodes_per_cell: 15
  seed: 0                  # the same seed gives the same episodes to every strategy
execution:
  # The model is the bottleneck, not the CPU: more workers than cores is fine.
  workers: 4
  episode_time_limit_s: 600
"""
    table6_text = f"""\
# CaP's Table VI (Code as Policies, Liang et al. 2022): 22 cells x 50 episodes, with CaP's
# hierarchy of language-model programs on {model}.
# strategy.name may also be cot or multi_agent.
# {_key_note(model)}
#   capbench run {table6}.yaml --workers 4 && capbench report results/{table6}
name: {table6}
{_STRATEGY.format(strategy="cap")}{_LIVE_LLM.format(model=quoted, name=table6)}\
tasks:
  suite: table6
  episodes_per_cell: 50
  seed: 0
execution:
  workers: 4
  episode_time_limit_s: 600
"""
    local_text = """\
# A model on your own OpenAI-compatible server (llama.cpp, vLLM, Ollama, ...), with the
# chain-of-thought strategy on the Fig. 2 cells. No key is needed for a local server.
# Set model to openai/<the name your server serves> and api_base to its /v1 address:
#   capbench run local_server.yaml --set llm.model=openai/qwen2.5-coder \\
#     --set llm.api_base=http://127.0.0.1:11434/v1
name: local_server
strategy:
  name: cot
llm:
  backend: litellm
  model: openai/local-model
  api_base: http://127.0.0.1:8000/v1
  temperature: 0.0
  max_tokens: 1024
  timeout_s: 300           # local models can be slow
  max_concurrency: 2
  # Unknown to litellm's price list: say what a million tokens cost (0 for your own GPU).
  prices:
    openai/local-model: {prompt: 0.0, completion: 0.0}
  cassette: cassettes/local_server.jsonl
  cassette_mode: cache
tasks:
  suite: fig2
  episodes_per_cell: 5
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 900
"""
    return [
        Starter("demo.yaml", demo, "the offline demo (replayed; no key)"),
        Starter(f"{fig2}.yaml", fig2_text, f"Fig. 2, multi-agent chain on {model}"),
        Starter(f"{table6}.yaml", table6_text, f"CaP's Table VI, cap on {model}"),
        Starter("local_server.yaml", local_text, "a model on your own OpenAI-compatible server"),
    ]


def write_starters(folder: Path, model: str, *, force: bool) -> list[tuple[Path, str]]:
    """Write the starter set into `folder`; refuses to replace a file unless `force`.

    Returns each written file with what it is for."""
    from capbench.core.data import data_dir

    files = starters(model)
    written = [(folder / s.name, s.purpose) for s in files]
    written.append((folder / DEMO_CASSETTE, "the demo's recorded answers"))
    if folder.exists() and not folder.is_dir():
        raise OverwriteError(f"{folder} is a file, not a folder; choose a folder for the configs")
    existing = [path for path, _ in written if path.exists()]
    if existing and not force:
        names = ", ".join(str(p) for p in existing)
        raise OverwriteError(f"{names} already exist{'s' if len(existing) == 1 else ''}; "
                             "pass --force to overwrite, or choose another folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for starter in files:
            (folder / starter.name).write_text(starter.text, encoding="utf-8")
        shutil.copyfile(data_dir("fixtures") / DEMO_CASSETTE, folder / DEMO_CASSETTE)
    except OSError as exc:
        raise CapbenchError(f"cannot write the starter configs into {folder}: {exc}") from None
    return written


@app.command("init")
def init(
    folder: Annotated[Path, typer.Argument(help="Where to write the configs.")] = Path("."),
    model: Annotated[str, typer.Option(
        help="litellm model string for the Fig. 2 and Table VI configs.")] = "openai/gpt-4o",
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing files.")] = False,
) -> None:
    """Write starter configs: the offline demo, Fig. 2, Table VI, a local server."""
    if not re.fullmatch(r"\S+", model):
        raise CapbenchError(f"--model {model!r} is not a litellm model string (one word, no "
                            "spaces), such as openai/gpt-4o")
    for path, purpose in write_starters(folder, model, force=force):
        console.print(f"wrote {path}  [dim]{purpose}[/]", highlight=False, soft_wrap=True)
    demo = folder / "demo.yaml"
    console.print(f"next: capbench run {demo} && capbench report results/demo",
                  highlight=False, soft_wrap=True)
