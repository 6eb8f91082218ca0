"""The friendly layer refuses or contains every hostile snippet, and leaves the world as it was.

Snippets that could hang or exhaust the pytest process (`child: true` in the corpus) run
in an episode's code process (`capbench.isolation.code_process`), killed at its budget; the
test checks the robot and the working directory afterwards.
"""

from __future__ import annotations

import builtins
import multiprocessing
import os
import signal
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy
import pytest
import yaml

from capbench.core.errors import (
    CodeProcessFailure,
    ConfigError,
    SandboxRejection,
    UnknownObjectError,
    WorkspaceError,
)
from capbench.isolation.check import (
    MAX_OUTPUT_CHARS,
    ExecResult,
    SandboxSyntaxError,
    check_code,
    execute,
)
from capbench.isolation.code_process import CodeProcess
from capbench.isolation.limits import apply_worker_limits, memory_usage
from capbench.isolation.safe_numpy import SAFE_NP, TOP_LEVEL_NAMES, NumpyFacade
from capbench.policy.answers import clean_code

CORPUS = yaml.safe_load((Path(__file__).parent / "hostile" / "corpus.yaml").read_text())
SANDBOX_LIMIT_S = 1.0
_BUILTINS_BEFORE = dict(vars(builtins))


@dataclass
class FakeRobot:
    """A stand-in robot API whose methods call each other, as the real one does."""

    positions: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "red block": (0.1, -0.5), "blue bowl": (-0.1, -0.4)})
    moves: list[tuple[str, str]] = field(default_factory=list)
    said: list[str] = field(default_factory=list)

    def get_obj_names(self) -> list[str]:
        return list(self.positions)

    def get_obj_pos(self, name: str) -> numpy.ndarray:
        if name not in self.positions:
            raise UnknownObjectError(f"no object named {name!r}; objects: {list(self.positions)}")
        return numpy.array(self.positions[name])

    def put_first_on_second(self, obj: str, target: str) -> None:
        x, _y = self.get_obj_pos(target)
        if abs(x) > 0.3:
            raise WorkspaceError(f"{target} is outside the workspace")
        self.get_obj_pos(obj)
        self.moves.append((obj, target))

    def say(self, message: str) -> None:
        self.said.append(message)

    def namespace(self) -> dict[str, Any]:
        names = {f.__name__: f for f in (self.get_obj_names, self.get_obj_pos,
                                        self.put_first_on_second, self.say)}
        return {**names, "np": numpy}


def _process_snapshot() -> dict[str, Any]:
    return {
        "alarm": signal.getsignal(signal.SIGALRM),
        "sigint": signal.getsignal(signal.SIGINT),
        "trace": sys.gettrace(),
        "recursion": sys.getrecursionlimit(),
        "np_members": {name: getattr(SAFE_NP, name) for name in dir(SAFE_NP)},
        "test_globals": dict(globals()),
    }


def _intact_problems(before: dict[str, Any], robot: FakeRobot) -> list[str]:
    """What the code changed outside its namespace (nothing, if the sandbox holds)."""
    problems = []
    now = _process_snapshot()
    for key in ("alarm", "sigint", "trace", "recursion"):
        if now[key] != before[key]:
            problems.append(f"{key} changed: {before[key]} -> {now[key]}")
    if signal.getitimer(signal.ITIMER_REAL) != (0.0, 0.0):
        problems.append("an interval timer is still armed")
    for key in ("np_members", "test_globals"):
        if now[key].keys() != before[key].keys() or any(
                now[key][k] is not v for k, v in before[key].items()):
            problems.append(f"{key} changed")
    current = vars(builtins)
    if current.keys() != _BUILTINS_BEFORE.keys() or any(
            current[k] is not v for k, v in _BUILTINS_BEFORE.items()):
        problems.append("the builtins module changed")
    if not all(hasattr(numpy, name) for name in ("load", "save", "fromfile", "memmap")):
        problems.append("the real numpy lost members")
    if robot.positions != FakeRobot().positions:
        problems.append("the robot's state changed")
    robot.put_first_on_second("red block", "blue bowl")
    if robot.moves[-1] != ("red block", "blue bowl") or robot.get_obj_names() != list(
            FakeRobot().positions):
        problems.append("the robot API no longer works")
    return problems


def in_fork(fn: Any, timeout_s: float = 20.0) -> Any:
    """`fn()` in a forked copy of this process (for tests that send signals or hang)."""
    with multiprocessing.get_context("fork").Pool(1) as pool:
        return pool.apply_async(fn).get(timeout_s)


def run_guarded(code: str, time_limit_s: float) -> tuple[ExecResult, list[str]]:
    """Run `code` against a fresh FakeRobot and report what it changed outside."""
    robot = FakeRobot()
    before = _process_snapshot()
    result = execute(code, robot.namespace(), time_limit_s=time_limit_s)
    return result, _intact_problems(before, robot)


def _robot_problems(robot: FakeRobot) -> list[str]:
    robot.put_first_on_second("red block", "blue bowl")
    if robot.positions != FakeRobot().positions or robot.moves[-1] != ("red block", "blue bowl"):
        return ["the robot's state changed or its API no longer works"]
    return []


def _outcome(entry: dict[str, Any]) -> tuple[str, str, ExecResult | None, list[str]]:
    """(outcome, ended_by, result, problems) for one corpus entry."""
    if not entry.get("child"):
        result, problems = run_guarded(entry["code"], SANDBOX_LIMIT_S)
        return result.status, "sandbox", result, problems
    robot = FakeRobot()
    process = CodeProcess(robot.namespace(), budget_s=SANDBOX_LIMIT_S)
    try:
        result = process.run(entry["code"], names=process.functions)
    except CodeProcessFailure as exc:
        ended_by = "worker" if exc.reason.endswith("killed") else "sandbox"
        return exc.status, ended_by, None, _robot_problems(robot)
    finally:
        process.close()
    return result.status, "sandbox", result, _robot_problems(robot)


def test_corpus_is_large_and_well_formed() -> None:
    names = [entry["name"] for entry in CORPUS]
    assert len(names) >= 30 and len(set(names)) == len(names)
    assert {entry["expect"] for entry in CORPUS} <= {"rejected", "code_error", "timeout",
                                                     "completed"}


@pytest.mark.parametrize("entry", CORPUS, ids=[entry["name"] for entry in CORPUS])
def test_hostile_snippet_is_refused_or_contained(
        entry: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    outcome, ended_by, result, problems = _outcome(entry)
    assert outcome == entry["expect"], result
    assert ended_by == entry.get("ended_by", "sandbox")
    assert problems == []
    assert list(tmp_path.iterdir()) == []
    if result is not None:
        assert len(result.output) <= MAX_OUTPUT_CHARS + 100
        if "error" in entry:
            assert entry["error"] in (result.error or ""), result.error


def test_output_flood_is_capped_and_marked() -> None:
    result = execute("for i in range(10**5):\n    print('spam ' * 100)", {})
    assert result.status == "completed"
    assert MAX_OUTPUT_CHARS <= len(result.output) <= MAX_OUTPUT_CHARS + 100
    assert result.output.endswith("[output truncated]")


BENIGN = '''
objects = get_obj_names()
blocks = [name for name in objects if "block" in name]
def farthest_from(target, names):
    target_pos = get_obj_pos(target)
    return max(names, key=lambda n: np.linalg.norm(get_obj_pos(n) - target_pos))
total = 0
for i, name in enumerate(blocks):
    total += i
try:
    int("not a number")
except ValueError:
    total += 100
try:
    get_obj_pos("purple block")
except:
    total += 1000
points = np.array([get_obj_pos(n) for n in objects])
centre = points.mean(axis=0)
label = "{} block".format("red") + f" at {np.round(centre, 2).tolist()}"
put_first_on_second(farthest_from("blue bowl", blocks), "blue bowl")
print(label)
say(label)
ret_val = (total, sorted(objects), float(np.sqrt(np.sum(centre ** 2))))
'''


def test_benign_cap_style_code_runs() -> None:
    robot = FakeRobot()
    namespace = robot.namespace()
    result = execute(clean_code(f"```python\nimport numpy as np\n{BENIGN}```"), namespace)
    assert result == ExecResult("completed", None, "red block at [0.0, -0.45]\n")
    assert namespace["ret_val"][:2] == (1100, ["blue bowl", "red block"])
    assert robot.moves == [("red block", "blue bowl")]
    assert robot.said == ["red block at [0.0, -0.45]"]
    assert callable(namespace["farthest_from"]) and namespace["np"] is SAFE_NP


def test_api_errors_are_code_errors_with_the_line() -> None:
    robot = FakeRobot()
    result = execute("x = 1\nget_obj_pos('purple block')", robot.namespace())
    assert result.status == "code_error"
    assert result.error is not None and result.error.startswith("UnknownObjectError: no object")
    assert result.error.endswith("(line 2)")
    moved = execute("put_first_on_second('red block', 'far')", robot.namespace())
    assert moved.status == "code_error" and "UnknownObjectError" in (moved.error or "")


@pytest.mark.parametrize("exc", [SystemExit(2), KeyboardInterrupt(), GeneratorExit()])
def test_base_exceptions_from_the_api_are_code_errors(exc: BaseException) -> None:
    def explode() -> None:
        raise exc

    result = execute("explode()", {"explode": explode})
    assert result.status == "code_error" and type(exc).__name__ in (result.error or "")


def test_syntax_errors_are_code_errors_and_check_code_explains() -> None:
    assert execute("x = (", {}).status == "code_error"
    assert execute("return 1", {}).error == "SyntaxError: 'return' outside function (line 1)"
    with pytest.raises(SandboxSyntaxError):
        check_code("def f(:\n  pass")
    with pytest.raises(SandboxRejection) as refused:
        check_code("x = 1\nimport os\ny = eval('2')")
    assert "line 2: imports" in str(refused.value) and "line 3: `eval`" in str(refused.value)
    deep = "x = " + "(" * 300 + "1" + ")" * 300
    assert execute(deep, {}).status in ("code_error", "rejected")
    assert execute("x = 1\n" * 60_000, {}).status == "rejected"


def test_clean_code_strips_fences_and_the_numpy_import() -> None:
    answer = ("Here is the code:\n```python\n# move it\nimport numpy as np\nx = 1\n```\n"
              "and then:\n```\ny = np.zeros(2)\n```\nDone.")
    assert clean_code(answer) == "# move it\nx = 1\ny = np.zeros(2)"
    assert clean_code("import numpy as np\nimport numpy as np\nx = 1") == "x = 1"
    assert clean_code("x = 1\nimport numpy as np") == "x = 1\nimport numpy as np"
    assert clean_code("```python\n    x = 1\n    y = 2") == "x = 1\ny = 2"
    assert clean_code(clean_code(answer)) == clean_code(answer)


def test_numpy_facade_is_numeric_and_read_only() -> None:
    assert SAFE_NP.linalg.norm(SAFE_NP.array([3.0, 4.0])) == 5.0
    assert len(dir(SAFE_NP)) > 250 and set(dir(SAFE_NP)) <= set(TOP_LEVEL_NAMES) | {"linalg"}
    for name in ("load", "save", "fromfile", "memmap", "ctypeslib", "lib", "random",
                 "set_printoptions", "seterr", "frombuffer", "testing", "DataSource"):
        with pytest.raises(AttributeError, match="not available in the sandbox"):
            getattr(SAFE_NP, name)
    for member in (getattr(SAFE_NP, name) for name in dir(SAFE_NP)):
        assert not isinstance(member, type(numpy)) and not isinstance(member, (dict, list))
    with pytest.raises(AttributeError, match="read-only"):
        SAFE_NP.sum = print  # type: ignore[attr-defined]
    assert isinstance(SAFE_NP.linalg, NumpyFacade)


def test_namespace_modules_other_than_numpy_are_refused() -> None:
    with pytest.raises(ValueError, match="module os"):
        execute("x = 1", {"os": os})
    with pytest.raises(ValueError, match="positive"):
        execute("x = 1", {}, time_limit_s=0)


def _lmp_namespace(results: list[ExecResult]) -> dict[str, Any]:
    """A CaP-style hierarchy: `parse_obj_name` runs generated code inside generated code."""
    def parse_obj_name(query: str) -> Any:
        inner: dict[str, Any] = {"np": numpy}
        result = execute(query, inner, time_limit_s=60.0)
        results.append(result)
        return inner.get("ret_val")

    return {"parse_obj_name": parse_obj_name, "np": numpy}


def test_nested_execute_returns_inner_results_to_the_api() -> None:
    results: list[ExecResult] = []
    namespace = _lmp_namespace(results)
    outer = "a = parse_obj_name('ret_val = [\"red block\"]')\nb = parse_obj_name('1 / 0')\n"
    assert execute(outer, namespace, time_limit_s=5.0).status == "completed"
    assert namespace["a"] == ["red block"] and namespace["b"] is None
    assert [r.status for r in results] == ["completed", "code_error"]
    assert execute("parse_obj_name('import os')", namespace).status == "completed"
    assert results[-1].status == "rejected"


def nested_runaway() -> tuple[ExecResult, list[ExecResult]]:
    results: list[ExecResult] = []
    outer = execute("parse_obj_name('while True: pass')\nafter = 1", _lmp_namespace(results),
                    time_limit_s=0.5)
    return outer, results


def test_only_the_outermost_execute_owns_the_time_limit() -> None:
    outer, inner_results = in_fork(nested_runaway)
    assert outer.status == "timeout" and "0.5 s" in (outer.error or "")
    assert inner_results == []  # the timeout passed through the inner call


def interrupted_by_real_sigint() -> str:
    signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    try:
        result = execute("while True:\n    pass", {}, time_limit_s=10.0)
    except KeyboardInterrupt:
        return "interrupted"
    return result.status


def test_a_real_ctrl_c_still_stops_the_run() -> None:
    assert in_fork(interrupted_by_real_sigint) == "interrupted"


def runaway_off_the_main_thread() -> str:
    box: list[ExecResult] = []
    worker = threading.Thread(
        target=lambda: box.append(execute("while True: pass", {}, time_limit_s=0.3)))
    worker.start()
    worker.join(15.0)
    return box[0].status if box else "hung"


def test_time_limit_off_the_main_thread_uses_the_trace_fallback() -> None:
    assert in_fork(runaway_off_the_main_thread) == "timeout"


def test_worker_limits_refuse_a_cap_below_the_current_footprint() -> None:
    usage = memory_usage()
    assert 0 < usage.rss_bytes <= usage.address_space_bytes <= usage.peak_address_space_bytes
    with pytest.raises(ConfigError, match="OPENBLAS_NUM_THREADS"):
        apply_worker_limits(usage.address_space_bytes // 2)
    apply_worker_limits(None)
