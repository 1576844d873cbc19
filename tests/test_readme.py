"""The README is a user's front door: every command it shows exists, and the short ones run.

The shell blocks are read out of README.md itself: `make` targets must be Makefile targets,
`ntrailer` command lines must parse, and the short ones are run as written (in a scratch folder
holding a link to the bundled scenarios, so nothing is written into the checkout), the runs
shortened with --t-final except the demo's own, whose printed line and files must be the ones the
README shows.  The Python block runs as written and must print what its comments say.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

from ntrailer_sym import cli

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README, flags=re.S | re.M)


def shell_commands() -> list[list[str]]:
    commands = []
    for block in blocks("sh"):
        for line in block.splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                commands.append(shlex.split(line))
    return commands


def ntrailer_args(words: list[str]) -> list[str] | None:
    if words[0] in ("ntrailer", ".venv/bin/ntrailer"):
        return words[1:]
    return None


def test_readme_is_a_short_front_door_and_its_links_exist():
    assert len(README.encode()) < 12 * 1024
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    assert {"docs/api.md", "docs/scenario_format.md", "docs/install.md"} <= set(links)
    for link in links:
        if not link.startswith("http"):
            assert (ROOT / link).exists(), link
    for page in (ROOT / "docs").glob("*.md"):  # and the docs' own relative links
        for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if not link.startswith("http"):
                assert (page.parent / link).exists(), (page.name, link)


def test_every_make_target_and_ntrailer_command_line_exists():
    targets = set(re.findall(r"^([a-z][a-z-]*):", (ROOT / "Makefile").read_text(), flags=re.M))
    commands = shell_commands()
    assert any(c[:2] == ["make", "demo"] for c in commands) and any(c[:2] == ["make", "test"] for c in commands)
    parser = cli.build_parser()
    for words in commands:
        if words[0] == "make":
            assert words[1] in targets, words
        elif (args := ntrailer_args(words)) is not None and args != ["--help"]:
            parser.parse_args(args)  # a malformed command line exits 2 here
        else:
            assert words[0] in ("ntrailer", ".venv/bin/ntrailer"), words
    synopsis = README.split("## Command line", 1)[1].split("```\n", 2)[1]
    usage = {name: p.format_usage() for name, p in parser._subparsers._group_actions[0].choices.items()}
    for line in synopsis.splitlines():
        name = line.split()[1]
        for option in re.findall(r"--[a-z-]+", line):  # every option the synopsis names exists
            assert option in usage[name], (name, option)


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=900)


def test_the_readmes_commands_run_as_written(tmp_path):
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    demo_line = next(line for line in README.splitlines() if line.startswith("scenario1: converged at t="))
    ran = 0
    for words in shell_commands():
        args = ntrailer_args(words)
        if args is None:
            continue
        if args[:1] == ["run"] and args[1] != "scenarios/scenario1.toml":
            args = [*args, "--t-final", "2"]  # the user's own copy: a short run is enough here
        proc = _run(args, tmp_path)
        assert proc.returncode == 0, (words, proc.stderr[-2000:])
        ran += 1
        if args[:2] == ["run", "scenarios/scenario1.toml"]:  # what make demo runs: the README's line and files
            line = proc.stdout.splitlines()[0]
            pieces = [p.strip(" ,") for p in demo_line.split("...")]
            position = 0
            for piece in pieces:
                assert piece in line[position:], (piece, line)
                position = line.index(piece, position) + len(piece)
            out = tmp_path / args[args.index("--out") + 1]
            shown = set(re.findall(r"`([a-z_]+\.(?:png|json|npz))`", README))
            assert shown == {p.name for p in out.iterdir()}, (shown, sorted(out.iterdir()))
            assert f"outputs in {out.relative_to(tmp_path)}" in proc.stderr
    assert ran >= 4
    assert (tmp_path / "mine" / "scenario1.toml").exists() and (tmp_path / "out" / "mine" / "summary.json").exists()


def test_the_readmes_python_block_runs(tmp_path):
    (block,) = blocks("python")
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")  # its relative paths; s1.npz lands in tmp_path
    proc = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("converged 172.1")
    assert "start.position" in proc.stdout and "ellipses[2]" in proc.stdout
