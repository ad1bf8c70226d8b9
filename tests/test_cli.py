"""The `study-app` command, run as a user runs it: a real process with its own environment."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from study_app.studies.allocation import build_allocation_table


def run(tmp_path: Path, *args: str, input: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "STUDY_APP_DATA_DIR": str(tmp_path / "data")}
    env.pop("STUDY_APP_DATABASE_URL", None)
    return subprocess.run(
        [sys.executable, "-m", "study_app.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        input=input,
        timeout=120,
    )


def test_allocation_json_contract(tmp_path: Path) -> None:
    result = run(
        tmp_path,
        "allocation",
        "--conditions",
        "gestures,remote",
        "--participants",
        "16",
        "--seed",
        "7",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    table = json.loads(result.stdout)
    assert [row["slot"] for row in table] == list(range(1, 17))
    assert [tuple(row["order"]) for row in table] == build_allocation_table(["gestures", "remote"], 16, 7)
    assert sum(row["order"] == ["gestures", "remote"] for row in table) == 8


def test_allocation_bad_input_is_one_line_error(tmp_path: Path) -> None:
    result = run(tmp_path, "allocation", "--conditions", "a,a", "--participants", "4", "--seed", "1")
    assert (
        result.returncode == 2 and result.stderr.startswith("study-app:") and "Traceback" not in result.stderr
    )


def test_serve_refuses_a_database_behind_the_code(tmp_path: Path) -> None:
    result = run(tmp_path, "serve", "--port", "1")
    assert result.returncode == 2
    assert "study-app db upgrade" in result.stderr


def test_first_run_demo_user_verify_log_and_backup(tmp_path: Path) -> None:
    assert run(tmp_path, "db", "upgrade").returncode == 0
    first = run(tmp_path, "demo", "--first-run", "--participants", "4")
    assert first.returncode == 0, first.stderr
    assert "password:" in first.stdout
    again = run(tmp_path, "demo", "--first-run")
    assert "password:" not in again.stdout and "exists" in again.stdout

    added = run(tmp_path, "user", "add", "bob", "--role", "analyst")  # no TTY: the password is generated
    assert added.returncode == 0 and "Password:" in added.stdout
    assert "bob\tanalyst" in run(tmp_path, "user", "list").stdout

    ok = run(tmp_path, "verify-log", "demo")
    assert ok.returncode == 0 and "intact" in ok.stdout

    backup = tmp_path / "backup.sqlite3"
    assert run(tmp_path, "backup", "--out", str(backup)).returncode == 0
    with sqlite3.connect(backup) as copy:
        assert copy.execute("select count(*) from participant").fetchone()[0] == 4

    with sqlite3.connect(tmp_path / "data" / "study_app.sqlite3") as live:
        live.execute("update event set actor = 'mallory' where seq = 3")
    broken = run(tmp_path, "verify-log", "demo")
    assert broken.returncode == 1 and "BROKEN at event 3" in broken.stdout


@pytest.mark.parametrize("args", [["verify-log", "nope"], ["backup", "--out", "/nonexistent/dir/x.db"]])
def test_cli_errors_are_readable(tmp_path: Path, args: list[str]) -> None:
    run(tmp_path, "db", "upgrade")
    result = run(tmp_path, *args)
    assert result.returncode != 0 and "Traceback" not in result.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["verify-log", "no-such-study"],
        ["export-events", "no-such-study", "--out", "x"],
        ["export-gestures", "no-such-study", "x"],
    ],
)
def test_a_failing_command_prints_one_line_and_exits_2(tmp_path: Path, args: list[str]) -> None:
    # Run as `python -m study_app.cli`: the commands that live in their own modules raise the same
    # CliError as the rest (once, two classes: export-events printed a traceback and exited 1).
    assert run(tmp_path, "db", "upgrade").returncode == 0
    result = run(tmp_path, *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("study-app:") and "no-such-study" in lines[0], result.stderr
    assert not (tmp_path / "x").exists()


def test_nothing_imports_the_cli_back() -> None:
    # The domain modules never import the CLI, and `common` (the leaf) imports no other CLI module.
    import ast

    import study_app

    root = Path(study_app.__file__).parent
    offenders = []
    for path in sorted(root.rglob("*.py")):
        module = ".".join(path.relative_to(root.parent).with_suffix("").parts)
        leaf = module == "study_app.cli.common"
        if module.startswith("study_app.cli") and not leaf:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = (
                [node.module or ""] if isinstance(node, ast.ImportFrom)
                else [a.name for a in node.names] if isinstance(node, ast.Import) else []
            )
            if any(name == "study_app.cli" or name.startswith("study_app.cli.") for name in names):
                offenders.append(f"{module} imports {names}")
    assert offenders == []


def test_the_cli_package_runs_as_a_module_and_lists_every_command(tmp_path: Path) -> None:
    result = run(tmp_path, "--help")
    assert result.returncode == 0, result.stderr
    for command in ("serve", "db", "backup", "user", "participant", "demo", "allocation", "verify-log",
                    "report", "export-events", "export-gestures", "robot", "analyze"):
        assert command in result.stdout
    wait = run(tmp_path, "robot", "check", "--help")
    assert "minimum wait for discovery" in " ".join(wait.stdout.split())
