"""Every reason a task can end with, found in the code itself, says what the user can do next."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "wheelarm"
MODULES = ("task.py", "knock_task.py", "app.py")
# The last clause of a reason (after its last colon or semicolon) starts with what to do.
NEXT_STEP = re.compile(
    r"^(then )?(check|keep|move|close|tap|try|point|knock|restart|switch|bring|make sure)\b"
)
# Calls whose argument becomes a task's reason: an abort, a halt, a cancel, a task's result.
REASON_CALLS = {"TaskAbort": 0, "halted": 0, "_result": 1, "TaskResult": 1}


def text_of(node: ast.expr, constants: dict[str, ast.expr]) -> str:
    """A string literal or f-string as a template: a module constant put in shows as its text,
    any other value as ``{}``."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    assert isinstance(node, ast.JoinedStr), ast.dump(node)
    parts = []
    for value in node.values:
        inner = value.value if isinstance(value, ast.FormattedValue) else value
        if isinstance(inner, ast.Constant):
            parts.append(str(inner.value))
        elif isinstance(inner, ast.Name) and inner.id in constants:
            parts.append(text_of(constants[inner.id], constants))
        else:
            parts.append("{}")
    return "".join(parts)


class Reasons:
    """The reason templates of the modules, following names and calls to where they are made."""

    def __init__(self) -> None:
        self.functions: dict[str, ast.FunctionDef | ast.AsyncFunctionDef] = {}
        self.constants: dict[str, ast.expr] = {}
        self.found: dict[str, str] = {}  # template -> where
        for name in MODULES:
            tree = ast.parse((ROOT / name).read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    self.functions[node.name] = node
            for node in tree.body:
                if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
                    self.constants[node.targets[0].id] = node.value
        for name in MODULES:
            self._collect(ast.parse((ROOT / name).read_text()), name)

    def _collect(self, tree: ast.Module, module: str) -> None:
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Call):
                    called = node.func
                    name = called.attr if isinstance(called, ast.Attribute) else None
                    name = called.id if isinstance(called, ast.Name) else name
                    at = REASON_CALLS.get(name or "")
                    if at is not None and len(node.args) > at:
                        self._add(node.args[at], fn, f"{module}:{node.lineno}", set())
            if fn.name == "cancel" and fn.args.defaults:
                self._add(fn.args.defaults[0], fn, f"{module}:{fn.lineno}", set())

    def _add(self, node: ast.expr, fn: ast.AST, where: str, seen: set[str]) -> None:
        if isinstance(node, ast.Await):
            node = node.value
        if isinstance(node, ast.Constant) and node.value is None:
            return  # no reason: a task that ended done
        if isinstance(node, ast.IfExp):
            self._add(node.body, fn, where, seen)
            self._add(node.orelse, fn, where, seen)
        elif isinstance(node, ast.Constant | ast.JoinedStr):
            self.found[text_of(node, self.constants)] = where
        elif isinstance(node, ast.Name) and node.id in self.constants:
            self._add(self.constants[node.id], fn, where, seen)
        elif isinstance(node, ast.Name):
            # A local: every value the function gives it (or the parameter, told by its callers).
            values = [
                a.value
                for a in ast.walk(fn)
                if isinstance(a, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == node.id for t in a.targets)
            ]
            assert values or node.id == "reason", f"{where}: cannot follow {node.id}"
            for value in values:
                self._add(value, fn, where, seen)
        elif isinstance(node, ast.Call):
            called = node.func
            name = called.attr if isinstance(called, ast.Attribute) else getattr(called, "id", "")
            assert name in self.functions, f"{where}: cannot follow {ast.dump(called)}"
            if name in seen:
                return
            target = self.functions[name]
            for ret in ast.walk(target):
                if isinstance(ret, ast.Return) and ret.value is not None:
                    self._add(ret.value, target, f"{where} via {name}", seen | {name})
        elif isinstance(node, ast.Attribute):
            # The task's own fields (a halt's or a cancel's reason) are set by the calls above.
            assert node.attr in ("reason", "_halt_reason", "_cancel_reason"), where
        else:
            raise AssertionError(f"{where}: a reason made in a way this test does not know")


REASONS = Reasons().found


def test_the_walk_finds_the_reasons_it_should() -> None:
    assert len(REASONS) >= 25
    texts = " | ".join(REASONS)
    for known in (
        "lost sight of the button",
        "the camera stopped sending images",
        "the finger backed off",
        "the arm stopped (",
        "internal error",
        "no contact within",
        "the surface gave way",
        "cancelled by the user",
        "stopped by the user",
        "could not build a 3D view",
        "could not reach the button in",
    ):
        assert known in texts, known


@pytest.mark.parametrize("template", sorted(REASONS), ids=lambda t: t[:60])
def test_every_reason_says_what_to_do_next(template: str) -> None:
    last = re.split(r"[:;]", template)[-1].strip()
    assert NEXT_STEP.match(last), f"{REASONS[template]}: {template!r} gives no next step"
