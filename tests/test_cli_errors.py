"""Bad command lines and files, through real ``zentrack`` processes: each is one line on
stderr naming the flag or field, exit 2, no traceback — nothing started, nothing written.
And a reader that goes away (``zentrack … | head -1``) ends the command quietly.

(A plugin that does not load is tests/test_plugins.py's; the scenario fields, flags and
files checked in process are tests/test_fuzz_zenoh.py's.)
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

HOTSWAP = "deploy/hotswap.toml"  # switches at t = 8 and 16 s of 25 s


def _cases(rt, tmp: Path) -> dict[str, tuple[list[str], list[str]]]:
    """name -> (zentrack argv, what the one line must say)."""
    folder = tmp / "a_folder.toml"
    folder.mkdir()
    binary = tmp / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    hotswap = str(rt.REPO / HOTSWAP)
    bare = ["--connect", "127.0.0.1:7447"]
    want_bare = ["--connect 127.0.0.1:7447", "tcp/127.0.0.1:7447"]
    return {
        "echo --connect": (["echo", "r1/pose", *bare, "--duration", "1"], want_bare),
        "select --connect": (["select", "r1", "fixed", *bare], want_bare),
        "top --connect": (["top", "--once", *bare], want_bare),
        "view --connect": (["view", "--ws-port", str(rt.free_port()), *bare], want_bare),
        "simulate folder": (["simulate", str(folder)], [str(folder), "cannot read"]),
        "simulate binary": (["simulate", str(binary)], [str(binary), "not UTF-8"]),
        "select --timeout": (["select", "r1", "fixed", "--timeout", "-1"], ["--timeout", "-1"]),
        "launch --timeout": (
            ["launch", hotswap, "--lockstep", "--timeout", "-1", "--out", str(tmp / "run")],
            ["zentrack launch: --timeout", "-1"],
        ),
        "echo --count": (["echo", "r1/pose", "--count", "-1", "--duration", "1"], ["--count"]),
        "switch before 0": (
            ["simulate", hotswap, "--set", "robots.0.switches.1.t=-3"],
            ["robots[0].switches[1].t", "-3"],
        ),
        "switch after the end": (
            ["simulate", hotswap, "--set", "duration=5"],
            ["robots[0].switches[0].t", "8 s is after", "duration 5 s"],
        ),
        "demo --set": (
            ["demo", "--set", "duratoin=3", "--out", str(tmp / "demo")],
            ["zentrack demo: duratoin: unknown field", "'duration'"],
        ),
    }


def test_bad_input_is_one_line_and_exit_2(rt, tmp_path: Path) -> None:
    cases = _cases(rt, tmp_path)
    running = {
        k: subprocess.Popen(
            rt.zentrack_argv(*argv),
            cwd=tmp_path,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k, (argv, _) in cases.items()
    }
    failures = []
    try:
        for k, p in running.items():
            _, err = p.communicate(timeout=120)
            lines = err.splitlines()
            said = len(lines) == 1 and all(w in lines[0] for w in cases[k][1])
            if p.returncode != 2 or not said:
                failures.append(f"{k}: exit {p.returncode}, stderr:\n{err[-1500:]}")
            else:
                print(f"  {k}: {lines[0][:150]}")
    finally:
        for p in running.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert not failures, "\n".join(failures)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["a_folder.toml", "binary.toml"], f"a bad start wrote {left}"


@pytest.mark.parametrize("unbuffered", [False, True], ids=["buffered", "unbuffered"])
@pytest.mark.parametrize("argv", [["schema"], ["simulate", HOTSWAP]], ids=["schema", "simulate"])
def test_a_reader_gone_ends_the_command_quietly(rt, argv: list[str], unbuffered: bool) -> None:
    """stdout a pipe whose reader has closed (``| head -1`` once head is done): no
    BrokenPipeError traceback nor "Exception ignored", exit 141 (128 + SIGPIPE, as the shell
    reports a filter SIGPIPE killed)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1" if unbuffered else ""}
    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run(
            rt.zentrack_argv(*argv),
            cwd=rt.REPO,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=w,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(w)
    assert (p.returncode, p.stderr) == (141, ""), p.stderr[-2000:]


def test_demo_into_an_earlier_demo_is_refused_once(rt, tmp_path: Path) -> None:
    """``zentrack demo --out DIR`` where DIR holds an earlier demo's run: one line naming it
    and ``--force``, exit 2, before any run (each launch would refuse, one by one); nothing in
    the folder touched."""
    earlier = tmp_path / "demo" / "paper_circle"
    earlier.mkdir(parents=True)
    (earlier / "run.mcap").write_bytes(b"an earlier log")
    p = subprocess.run(
        rt.zentrack_argv("demo", "--out", str(tmp_path / "demo")),
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = p.stderr.splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr[-2000:]
    assert "paper_circle" in lines[0] and "--force" in lines[0]
    assert sorted(x.name for x in (tmp_path / "demo").iterdir()) == ["paper_circle"]
    assert (earlier / "run.mcap").read_bytes() == b"an earlier log"
