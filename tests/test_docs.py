"""The documentation: the README's shape, the MkDocs site built with ``--strict``, every code block of
the pages and of the README's quick start run, and the figures the pages quote against their source.

Code blocks: a ```` ```bash ```` block runs as a bash script and a ```` ```python ```` block as a
Python script, in one temporary folder per page (``scripts/`` and the running virtual environment
linked into it as ``scripts`` and ``.venv``), within a minute of CPU time per command (a shared
machine's load stretches the wall-clock time; four minutes of it per command is taken as a hang). A block preceded by
``<!-- not run: REASON -->`` is not run; ```` ```text ````, ```` ```toml ```` and the others never
are; a block the same as another runs once. A ```` ```text ```` block preceded by ``<!-- the output of the block above -->`` holds lines
the block above must print (lines with a wall-clock time aside).
"""

from __future__ import annotations

import dataclasses
import os
import re
import resource
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest

import hover_twin

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
RUN_LANGUAGES = ("bash", "python")
SECONDS_PER_COMMAND = 60  # of CPU time: a command of the documentation takes at most a minute
WALL_GUARD = 4  # a block that takes longer than this many minutes per command of wall-clock time hangs
OUTPUT_MARK = "<!-- the output of the block above -->"
NOT_RUN = re.compile(r"<!-- not run: \S.* -->")
FENCE = re.compile(r"^```(\S*)[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)
# sentences of a project's own history have no place in its documentation
HISTORY = re.compile(r"earlier version|in this version|this machine|previous version|used to be|no longer (does|has)", re.I)


@dataclasses.dataclass
class Block:
    page: str
    index: int
    language: str
    text: str
    skip: str | None  # why it is not run
    expected: str | None = None  # lines it must print

    @property
    def commands(self) -> list[str]:
        return [line for line in self.text.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def blocks_of(name: str, text: str) -> list[Block]:
    out: list[Block] = []
    for i, m in enumerate(FENCE.finditer(text)):
        before = text[: m.start()].rstrip().splitlines()[-1:] or [""]
        mark = before[0].strip()
        block = Block(name, i, m.group(1), m.group(2), NOT_RUN.fullmatch(mark) and mark or None)
        if mark == OUTPUT_MARK:
            runnable = [b for b in out if b.language in RUN_LANGUAGES]
            assert runnable and out[-1] is runnable[-1], f"{name}: an output block follows no runnable block"
            runnable[-1].expected = block.text
        out.append(block)
    return out


def readme_quick_start() -> str:
    text = README.read_text()
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", text, re.S | re.M).group(1)
    return section


def page_blocks() -> list[Block]:
    blocks = blocks_of("README.md", readme_quick_start())
    for page in sorted(DOCS.glob("*.md")):
        blocks += blocks_of(page.name, page.read_text())
    return blocks


ALL_BLOCKS = page_blocks()
# a block the same as an earlier one (the site's quick start is the README's) runs once
RUN_BLOCKS = list({b.text: b for b in ALL_BLOCKS[::-1] if b.language in RUN_LANGUAGES and b.skip is None}.values())
RUN_BLOCKS = [b for b in ALL_BLOCKS if any(b is r for r in RUN_BLOCKS)]


# ---------------------------------------------------------------------------- the README's shape


def test_the_readme_is_short_and_opens_with_the_two_commands():
    lines = README.read_text().splitlines()
    assert len(lines) <= 250, len(lines)
    first = FENCE.search(README.read_text())
    commands = [line for line in first.group(2).splitlines() if line.strip()]
    assert first.start() == 0 and len(commands) == 2, commands  # .ci/run runs these two verbatim
    assert commands[0].startswith("python3 -m venv .venv && .venv/bin/pip install -e '.[test]'")
    assert commands[1] == ".venv/bin/python -m pytest"
    quick = next(i for i, line in enumerate(lines, 1) if line == "## Quick start")
    assert quick <= 80, quick
    for heading in ("## Features", "## Documentation", "## Platforms", "## Citation", "## License"):
        assert heading in lines, heading
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_the_site_quick_start_is_the_readmes():
    index = (DOCS / "index.md").read_text()
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", index, re.S | re.M).group(1)
    assert [b.text for b in blocks_of("index.md", section)] == [b.text for b in blocks_of("README.md", readme_quick_start())]


def test_no_sentence_of_the_projects_history():
    for path in [README, *sorted(DOCS.glob("*.md"))]:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            assert not HISTORY.search(line), f"{path.name}:{n}: {line}"


def test_the_readmes_links_and_pictures_exist():
    text = README.read_text()
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert len(targets) >= 15
    for target in targets:
        assert (ROOT / target).exists(), target


def test_the_readme_shows_what_the_first_command_prints():
    """The summary block under the two commands is `hover-twin run`'s (wall time aside)."""
    shown = re.search(r"it prints:\n\n```text\n(.*?)```", README.read_text(), re.S).group(1)
    printed = subprocess.run([sys.executable, "-m", "hover_twin", "run"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert printed.returncode == 0, printed.stderr
    missing = missing_lines(shown, printed.stdout)
    assert not missing, missing


# --------------------------------------------------------------------------------- the site


def test_mkdocs_builds_the_site_strictly(tmp_path):
    """No broken link or anchor, no missing page, the API reference collected (mkdocs.yml: strict)."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-4000:]
    assert "WARNING" not in done.stderr, done.stderr[-4000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("simulate", "read_quarc", "HoverEnv", "hil"):
        assert f"hover_twin.{name}" in api, name
    assert (tmp_path / "site" / "report" / "recording.png").is_file()
    assert (tmp_path / "site" / "rig-guide" / "index.html").is_file()


def test_every_page_is_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in DOCS.glob("*.md"):
        assert re.search(rf":\s+{re.escape(page.name)}$", nav, re.M), page.name


def test_the_api_reference_documents_exactly_the_public_names():
    text = (DOCS / "api.md").read_text()
    documented = re.findall(r"^## `(\w+)`\n\n.*?\n\n::: ([\w.]+)$", text, re.M | re.S)
    assert [n for n, _ in documented] == list(hover_twin.__all__)
    for name, target in documented:
        obj = getattr(hover_twin, name)
        where = obj.__name__ if isinstance(obj, types.ModuleType) else f"{obj.__module__}.{obj.__qualname__}"
        assert target == where, (name, target, where)


# ------------------------------------------------------------------------- the code blocks run


def missing_lines(expected: str, printed: str) -> list[str]:
    """The expected lines (wall-clock ones aside) that the output does not hold."""
    have = {line.rstrip() for line in printed.splitlines()}
    return [line for line in expected.splitlines() if line.strip() and "wall time" not in line and line.rstrip() not in have]


@pytest.fixture(scope="module")
def page_folders(tmp_path_factory):
    """One working folder per page, shared by its blocks in order (a later block may use an earlier one's files)."""
    folders: dict[str, Path] = {}

    def folder(page: str) -> Path:
        if page not in folders:
            f = tmp_path_factory.mktemp(page.replace(".", "-"))
            (f / "scripts").symlink_to(ROOT / "scripts")
            (f / ".venv").symlink_to(Path(sys.prefix))
            folders[page] = f
        return folders[page]

    return folder


def test_the_blocks_are_marked():
    """Enough blocks run, and the README's quick start is among them."""
    readme = [b for b in RUN_BLOCKS if b.page == "README.md"]
    assert len(readme) == 1 and len(readme[0].commands) >= 6, readme
    assert len(RUN_BLOCKS) >= 11, len(RUN_BLOCKS)
    for b in ALL_BLOCKS:
        if b.language in RUN_LANGUAGES and b.skip is not None:
            assert b.skip.startswith("<!-- not run: ")


@pytest.mark.parametrize("block", RUN_BLOCKS, ids=[f"{b.page}-{b.index}" for b in RUN_BLOCKS])
def test_the_code_block_runs(block, page_folders):
    cwd = page_folders(block.page)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONUNBUFFERED": "1"}
    if block.language == "bash":
        # every background job must end with 0 too
        script = f"set -e -o pipefail\n{block.text}\nfor job in $(jobs -p); do wait $job || exit $?; done\n"
        argv = ["bash", "-c", script]
    else:
        argv = [sys.executable, "-c", block.text]
    commands = max(1, len(block.commands) if block.language == "bash" else 1)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    # the wall-clock guard is loose (a shared machine's load stretches it); the minute per command is CPU time
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=WALL_GUARD * SECONDS_PER_COMMAND * commands)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert done.returncode == 0, f"exit {done.returncode}\n{block.text}\n--- stderr\n{done.stderr[-3000:]}"
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert cpu_s <= SECONDS_PER_COMMAND * commands, f"{cpu_s:.0f} s of CPU time for {commands} commands"
    if block.expected is not None:
        missing = missing_lines(block.expected, done.stdout + done.stderr)
        assert not missing, f"not printed: {missing}\n--- output\n{(done.stdout + done.stderr)[-3000:]}"


# ------------------------------------------------------------- the figures the pages quote


def test_the_configuration_page_names_every_key_at_its_default():
    from hover_twin.config import CUSTOM_ONLY, TABLES, build_config
    from hover_twin.env.settings import EnvParams
    from hover_twin.params import RunConfig
    from hover_twin.sweep.settings import SweepSettings

    page = (DOCS / "configuration.md").read_text()
    section = re.search(r"^## Every key, with its default\n(.*?)(?=^## )", page, re.S | re.M).group(1)
    block = next(b for b in blocks_of("configuration.md", section) if b.language == "toml").text
    doc = tomllib.loads(block)
    commented = set(re.findall(r"^# (\w+) = ", block, re.M))
    assert commented == set(CUSTOM_ONLY)
    schema = {**TABLES, "sweep": SweepSettings, "env": EnvParams}
    assert list(doc) == list(schema), list(doc)
    for table, cls in schema.items():
        fields = {f.name for f in dataclasses.fields(cls)}
        listed = set(doc[table]) | (commented if table == "scenario" else set())
        assert listed == fields, (table, sorted(fields - listed), sorted(listed - fields))
    assert build_config({k: v for k, v in doc.items() if k in TABLES}) == RunConfig()
    assert SweepSettings(**doc["sweep"]) == SweepSettings()
    assert EnvParams(**doc["env"]) == EnvParams()


def test_the_rig_template_is_a_valid_config(tmp_path):
    from hover_twin.config import load_config

    guide = (DOCS / "rig-guide.md").read_text()
    template = next(b.text for b in blocks_of("rig-guide.md", guide) if b.language == "toml" and b.text.startswith("# rig.toml"))
    (tmp_path / "rig.toml").write_text(template)
    config = load_config(tmp_path / "rig.toml")
    assert config.controller.name == "lqr" and config.sensor.noise == 0.0
    sample = tomllib.loads((ROOT / "scripts" / "rig" / "quanser-sample.toml").read_text())
    assert config.lqr.q_diag == tuple(sample["lqr"]["q_diag"]) and config.lqr.bias_voltage == sample["lqr"]["bias_voltage"]


def test_the_lqr_gain_and_poles_quoted_are_the_designs():
    from hover_twin.controllers.lqr import closed_loop_poles, gain_matrix
    from hover_twin.controllers.lqr_params import LqrParams

    page = (DOCS / "controllers.md").read_text()
    rows = re.findall(r"^(front|back|left|right)\s+\[([^\]]*)\]$", page, re.M)
    assert [r[0] for r in rows] == ["front", "back", "left", "right"]
    quoted = np.array([[float(v) for v in r[1].split()] for r in rows])
    np.testing.assert_allclose(quoted, gain_matrix(LqrParams()), atol=0.051)
    poles = np.sort_complex(closed_loop_poles(LqrParams()))
    assert "-2.00 +/- 2.00j" in page and "-2.24 and -26.7" in page
    np.testing.assert_allclose(sorted(np.round(poles.real, 2)), sorted([-2.0, -2.0, -2.24, -2.24, -26.7, -26.7]), atol=0.051)


def test_the_rig_table_is_the_reports():
    """The Markdown table of 'The twin against a real rig' equals scripts/report/rig.md's, which
    scripts/rig_report.py writes."""

    def numbers(text: str, first_column: str) -> list[list[str]]:
        rows = [line for line in text.splitlines() if line.startswith(f"| {first_column}")]
        return [re.findall(r"\d+\.\d+", line.split("|", 3)[3]) for line in rows]

    page = (DOCS / "real-rig.md").read_text()
    report = (ROOT / "scripts" / "report" / "rig.md").read_text()
    for twin in ("default", "base keys, fitted on 0-5 s", "selected keys, fitted on 0-5 s", "selected keys, fitted on 0-10 s"):
        assert numbers(page, twin) == numbers(report, twin) and numbers(page, twin), twin


# ------------------------------------------------------------- the screenshot script's input


@pytest.mark.parametrize(
    "case, words",
    [
        ("no file", "no such file"),
        ("not an rrd", "is not an .rrd file (no RRF magic)"),
        ("bad size", "--size: expected WxH"),
        ("no chromium", "--chromium: no executable"),
    ],
)
def test_the_screenshot_script_refuses_bad_input_in_one_line(tmp_path, case, words):
    """scripts/rrd_screenshot.py (the pictures need Chromium, the tests do not)."""
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"RRF2" + b"\0" * 64)
    args = {
        "no file": [str(tmp_path / "none.rrd"), "out.png"],
        "not an rrd": [str(ROOT / "README.md"), "out.png"],
        "bad size": [str(rrd), "out.png", "--size", "big"],
        "no chromium": [str(rrd), "out.png", "--chromium", str(tmp_path / "no-chromium")],
    }[case]
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "rrd_screenshot.py"), *args], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and words in done.stderr, done.stderr
    assert not (tmp_path / "out.png").exists()
