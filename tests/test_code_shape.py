"""House rule: no function or method in phirl_gym/ is over ``MAX_LINES`` lines.

"When a function passes about 60 lines, split it." A function's length is ``end_lineno - lineno + 1`` of
its AST node: from the ``def`` line to its last line, docstring included, decorators not.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "phirl_gym"
MAX_LINES = 60
#: ``"<path under phirl_gym>:<function>"`` -> the length allowed for it. Empty: no function needs an
#: exception. Only generated code that cannot be split belongs here, with a comment saying why.
ALLOWED: dict[str, int] = {}


def long_functions(root: Path, limit: int = MAX_LINES, allowed: dict[str, int] | None = None) -> list[str]:
    """``file:line function (N lines)`` for every function or method under ``root`` over ``limit`` lines."""
    allowed = ALLOWED if allowed is None else allowed
    found = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        defs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
        for node in sorted(defs, key=lambda n: n.lineno):
            assert node.end_lineno is not None
            length = node.end_lineno - node.lineno + 1
            if length > max(limit, allowed.get(f"{rel}:{node.name}", 0)):
                found.append(f"{root.name}/{rel}:{node.lineno} {node.name} ({length} lines)")
    return found


def test_no_function_in_phirl_gym_is_over_the_limit() -> None:
    long = long_functions(PACKAGE)
    assert not long, f"{len(long)} function(s) over {MAX_LINES} lines; split them:\n" + "\n".join(long)


def test_every_allow_list_entry_names_an_existing_function() -> None:
    for key in ALLOWED:
        rel, name = key.rsplit(":", 1)
        source = (PACKAGE / rel).read_text(encoding="utf-8")
        assert any(
            isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == name
            for n in ast.walk(ast.parse(source))
        ), key


def _write_module(path: Path, body_lines: int) -> int:
    """A module with a method and a function of ``body_lines + 1`` lines each; the function's line."""
    body = [f"x{i} = {i}" for i in range(body_lines)]
    method = ["class A:", "    async def method(self):", *(f"        {line}" for line in body)]
    short = ["def short():", "    return 1"]
    function = ["def long():", *(f"    {line}" for line in body)]
    path.write_text("\n".join([*method, "", "", *short, "", "", *function]) + "\n")
    return len(method) + 2 + len(short) + 2 + 1


def test_the_check_names_each_long_function_and_method(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    line = _write_module(pkg / "sub" / "mod.py", MAX_LINES)  # each def is MAX_LINES + 1 lines
    assert long_functions(pkg, allowed={}) == [
        f"pkg/sub/mod.py:2 method ({MAX_LINES + 1} lines)",
        f"pkg/sub/mod.py:{line} long ({MAX_LINES + 1} lines)",
    ]
    assert long_functions(pkg, allowed={"sub/mod.py:long": MAX_LINES + 1}) == [
        f"pkg/sub/mod.py:2 method ({MAX_LINES + 1} lines)"
    ]
    _write_module(pkg / "sub" / "mod.py", MAX_LINES - 1)  # exactly MAX_LINES lines: allowed
    assert long_functions(pkg, allowed={}) == []
