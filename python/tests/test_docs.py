"""Every code block of the guide (`docs/*.md`) and of `README.md` is
accounted for, and the runnable ones run.

Each fenced block's info string says what happens to it:

- ``python``: executed with the installed `rbms`, a page's blocks in order
  in one namespace, in a fresh temporary directory.
- ``sh``: run with bash (``set -euo pipefail``), a page's blocks in order
  in one fresh temporary directory, with ``rbms`` on the ``PATH`` being the
  CLI binary (``RBMS_BIN``, else the newest of ``target/{release,debug}/rbms``
  under ``CARGO_TARGET_DIR`` or the repository; skipped with the reason
  when there is none). Every ``sh`` block must call ``rbms``.
- ``sh-no-run``: shown, not run (installation, cargo, long paper-profile
  runs, Slurm). Each ``rbms`` command in it (and ``cargo run --release --
  ARGS``, which runs ``rbms ARGS``) is still checked against the binary's
  ``--help``: its subcommand and every ``--flag`` must exist.
- ``rust``: an excerpt of a Rust file that the Rust build compiles and
  runs. Its first line is ``// <path from the repository root>``; every
  other line (``// ...`` marks an elision) must appear in that file, in
  order.
- ``text``, ``toml``: listings (output, file contents); not run.

Any other info string, or none, fails `test_every_block_is_accounted_for`,
so no block escapes silently. `test_a_broken_example_fails` holds the
runners themselves to failing on a broken block.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

RUN = {"python", "sh"}
SHOWN = {"sh-no-run", "rust", "text", "toml"}
KNOWN = RUN | SHOWN

#: Seconds one page's sh blocks, or one block of another kind, may take.
TIMEOUT = 600

FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})(?P<info>.*)$")


@dataclass
class Block:
    page: str  # repository-relative path
    line: int  # 1-based line of the opening fence
    info: str
    code: str

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line}"


def parse_blocks(text: str, page: str) -> list[Block]:
    """The fenced code blocks of a Markdown text, indentation (a block in
    a list item) removed. An unclosed fence is an error."""
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, fence, info = m.group("indent"), m.group("fence"), m.group("info").strip()
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines):
            close = FENCE.match(lines[i])
            if close and close.group("fence")[0] == fence[0] and len(close.group("fence")) >= len(fence) and not close.group("info").strip():
                break
            line = lines[i]
            body.append(line[len(indent):] if line.startswith(indent) else line.lstrip())
            i += 1
        else:
            raise AssertionError(f"{page}:{start + 1}: unclosed code fence")
        blocks.append(Block(page, start + 1, info, "\n".join(body) + "\n"))
        i += 1
    return blocks


def pages() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def page_blocks(page: Path) -> list[Block]:
    return parse_blocks(page.read_text(encoding="utf-8"), str(page.relative_to(REPO)))


def all_blocks() -> list[Block]:
    return [b for p in pages() for b in page_blocks(p)]


def page_id(page: Path) -> str:
    return str(page.relative_to(REPO))


# ---------------------------------------------------------------- runners


def run_python(blocks: list[Block], cwd: Path) -> None:
    """Execute `blocks` in order in one namespace, in `cwd`. A failure
    names the block's page and line (the traceback points into it)."""
    namespace: dict = {"__name__": "__docs__"}
    old = os.getcwd()
    os.chdir(cwd)
    try:
        for b in blocks:
            code = compile(b.code, f"{b.where} (python block)", "exec")
            try:
                exec(code, namespace)
            except BaseException as e:  # noqa: BLE001 (re-raised with the block's place)
                raise AssertionError(f"{b.where}: the python block failed: {e!r}") from e
    finally:
        os.chdir(old)


def calls_rbms(code: str) -> bool:
    return any(re.match(r"^\s*(\S+=\S+\s+)*rbms(\s|$)", line) for line in logical_lines(code))


def logical_lines(code: str) -> list[str]:
    """Shell lines with backslash continuations joined and comments dropped."""
    out, cur = [], ""
    for raw in code.splitlines():
        if raw.rstrip().endswith("\\"):
            cur += raw.rstrip()[:-1] + " "
            continue
        cur += raw
        if cur.strip() and not cur.strip().startswith("#"):
            out.append(cur)
        cur = ""
    if cur.strip():
        out.append(cur)
    return out


def run_sh(blocks: list[Block], cwd: Path, binary: Path) -> None:
    """Run `blocks` in order with bash in `cwd`, `rbms` being `binary`."""
    bindir = cwd / ".bin"
    bindir.mkdir(exist_ok=True)
    link = bindir / "rbms"
    if not link.exists():
        link.symlink_to(binary)
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}"}
    for b in blocks:
        assert calls_rbms(b.code), f"{b.where}: an sh block must run rbms (mark other commands sh-no-run)"
        script = "set -euo pipefail\n" + b.code
        p = subprocess.run(
            ["bash", "-c", script], cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT
        )
        sys.stdout.write(p.stdout)
        assert p.returncode == 0, (
            f"{b.where}: the sh block failed (exit {p.returncode}):\n{b.code}\n"
            f"stdout:\n{p.stdout[-4000:]}\nstderr:\n{p.stderr[-4000:]}"
        )


def rbms_commands(code: str) -> list[list[str]]:
    """The argument lists of the lines of `code` that run rbms."""
    out = []
    for line in logical_lines(code):
        words = shlex.split(line, comments=True)
        while words and re.match(r"^\w+=", words[0]):
            words = words[1:]  # VAR=value prefixes
        if words and words[0] == "rbms":
            out.append(words[1:])
        elif words[:2] == ["cargo", "run"] and "--" in words and "--example" not in words:
            out.append(words[words.index("--") + 1 :])  # `cargo run --release -- ARGS` runs rbms ARGS
    return out


def check_against_help(b: Block, binary: Path, help_cache: dict) -> None:
    """Each rbms command of a block that is not run names a real
    subcommand, and each of its --flags is in that subcommand's help."""
    for args in rbms_commands(b.code):
        path = args[:2] if args[:1] == ["experiment"] else args[:1]
        key = tuple(path)
        if key not in help_cache:
            p = subprocess.run([str(binary), *path, "--help"], capture_output=True, text=True, timeout=60)
            assert p.returncode == 0, f"{b.where}: `rbms {' '.join(path)}` is not a command:\n{p.stderr}"
            help_cache[key] = p.stdout
        for word in args:
            if word.startswith("--") and len(word) > 2:
                flag = word.split("=", 1)[0]
                assert re.search(re.escape(flag) + r"\b", help_cache[key]), (
                    f"{b.where}: `rbms {' '.join(path)}` has no option {flag}"
                )


def check_rust_excerpt(b: Block) -> None:
    lines = b.code.splitlines()
    m = re.match(r"^// (\S+\.rs)\b", lines[0] if lines else "")
    assert m, f"{b.where}: a rust block starts with `// <file it is an excerpt of>`"
    source = REPO / m.group(1)
    assert source.is_file(), f"{b.where}: {m.group(1)} does not exist"
    have = [line.strip() for line in source.read_text(encoding="utf-8").splitlines()]
    at = 0
    for line in lines[1:]:
        want = line.strip()
        if not want or want == "// ...":
            continue
        try:
            at = have.index(want, at) + 1
        except ValueError:
            raise AssertionError(f"{b.where}: not in {m.group(1)} (in this order): {want}") from None


def find_binary() -> tuple[Path | None, str]:
    """The CLI binary and where it came from, or None and why not."""
    env = os.environ.get("RBMS_BIN")
    if env:
        path = Path(env)
        # Named explicitly: a missing binary is an error, not a skip.
        assert path.is_file() and os.access(path, os.X_OK), f"RBMS_BIN={env} is not an executable file"
        return path.resolve(), f"RBMS_BIN={env}"
    roots = [REPO / "target"]
    if os.environ.get("CARGO_TARGET_DIR"):
        roots.insert(0, Path(os.environ["CARGO_TARGET_DIR"]))
    found = [r / p / "rbms" for r in roots for p in ("release", "debug")]
    found = [f for f in found if f.is_file() and os.access(f, os.X_OK)]
    if not found:
        tried = ", ".join(str(r / p / "rbms") for r in roots for p in ("release", "debug"))
        return None, f"no rbms binary: set RBMS_BIN or build it (cargo build --release); tried {tried}"
    newest = max(found, key=lambda f: f.stat().st_mtime)
    return newest.resolve(), str(newest)


@pytest.fixture(scope="module")
def binary() -> Path:
    path, why = find_binary()
    if path is None:
        pytest.skip(why)
    return path


# ---------------------------------------------------------------- tests


def test_every_block_is_accounted_for():
    """Every block has one of the known info strings, and the guide has
    blocks of the kinds that run."""
    blocks = all_blocks()
    bad = [f"{b.where}: info string {b.info!r}" for b in blocks if b.info not in KNOWN]
    assert not bad, "code blocks with an unknown info string (use one of " + ", ".join(sorted(KNOWN)) + "):\n" + "\n".join(bad)
    kinds = {b.info for b in blocks}
    assert RUN <= kinds, f"the guide runs no {RUN - kinds} block"


def test_sh_blocks_call_rbms():
    bad = [b.where for b in all_blocks() if b.info == "sh" and not calls_rbms(b.code)]
    assert not bad, "sh blocks that do not run rbms (mark them sh-no-run): " + ", ".join(bad)


@pytest.mark.parametrize("page", [p for p in pages() if any(b.info == "python" for b in page_blocks(p))], ids=page_id)
def test_python_blocks_run(page, tmp_path):
    run_python([b for b in page_blocks(page) if b.info == "python"], tmp_path)


@pytest.mark.parametrize("page", [p for p in pages() if any(b.info == "sh" for b in page_blocks(p))], ids=page_id)
def test_sh_blocks_run(page, tmp_path, binary):
    run_sh([b for b in page_blocks(page) if b.info == "sh"], tmp_path, binary)


def test_commands_shown_but_not_run_exist(binary):
    cache: dict = {}
    checked = 0
    for b in all_blocks():
        if b.info == "sh-no-run":
            check_against_help(b, binary, cache)
            checked += len(rbms_commands(b.code))
    assert checked > 0


def test_rust_blocks_are_excerpts_of_compiled_files():
    blocks = [b for b in all_blocks() if b.info == "rust"]
    assert blocks
    for b in blocks:
        check_rust_excerpt(b)


# A broken example must fail: the runners above, on pages made to fail.

BROKEN_PAGE = """\
# A page

```python
x = 1
```

```python
assert x == 2, "x is not 2"
```

```sh
rbms fit --data does-not-exist.csv --out m.json
```

```sh-no-run
rbms fit --no-such-flag 3
```

```rust
// crates/rbms-core/examples/pendulum.rs
let this_line_is_nowhere = 1;
```

```bash
echo "an unknown info string"
```

```sh
echo "does not run rbms"
```
"""


def test_a_broken_example_fails(tmp_path):
    blocks = parse_blocks(BROKEN_PAGE, "broken.md")
    assert [b.info for b in blocks] == ["python", "python", "sh", "sh-no-run", "rust", "bash", "sh"]
    assert blocks[1].line == 7
    with pytest.raises(AssertionError, match=r"broken\.md:7: the python block failed"):
        run_python(blocks[:2], tmp_path)
    run_python(blocks[:1], tmp_path)  # the good one alone passes
    with pytest.raises(AssertionError, match=r"broken\.md:\d+: not in crates/rbms-core/examples/pendulum\.rs"):
        check_rust_excerpt(blocks[4])
    assert [b.info for b in blocks if b.info not in KNOWN] == ["bash"]
    assert not calls_rbms(blocks[6].code) and calls_rbms(blocks[2].code)
    assert rbms_commands("cargo run --release -- experiment run fig3a --profile quick\n") == [
        ["experiment", "run", "fig3a", "--profile", "quick"]
    ]
    assert rbms_commands("cargo run --release -p rbms-core --example pendulum\n") == []
    with pytest.raises(AssertionError, match="unclosed code fence"):
        parse_blocks("```sh\nrbms demo\n", "open.md")
    path, _ = find_binary()
    if path is None:
        return  # the sh runner's half is checked where the binary is
    with pytest.raises(AssertionError, match=r"broken\.md:11: the sh block failed"):
        run_sh([blocks[2]], tmp_path, path)
    with pytest.raises(AssertionError, match="has no option --no-such-flag"):
        check_against_help(blocks[3], path, {})
    with pytest.raises(AssertionError, match="must run rbms"):
        run_sh([blocks[6]], tmp_path, path)
