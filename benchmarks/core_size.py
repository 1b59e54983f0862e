"""Size of the numerical core (issue 24's list), per file: lines, docstring, comment, blank
and code lines.

The core is ``solvers/``, ``linalg/``, ``observability.py``, ``quadratic.py``, ``build.py``,
``estimate.py``, the Estimator's module and the model's compiled kernels.  With
``--at COMMIT`` the same count for a commit of the history (files that do not exist there
are skipped; before the ``linalg`` package the kernels were in ``kernels/`` and the
selected inverse in ``selinv.py``, which are counted too).

    .venv/bin/python benchmarks/core_size.py [--at COMMIT]
"""

from __future__ import annotations

import argparse
import io
import subprocess
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pmuse_opt/solvers/", "pmuse_opt/linalg/", "pmuse_opt/kernels/")
MODULES = ("observability.py", "quadratic.py", "build.py", "estimate.py", "estimator.py",
           "model_kernels.py", "selinv.py")


def core_files(commit=None):
    """Paths of the core's files in the work tree or at ``commit``."""
    if commit is None:
        names = [str(p.relative_to(ROOT)) for p in (ROOT / "pmuse_opt").rglob("*.py")]
    else:
        names = subprocess.run(["git", "ls-tree", "-r", "--name-only", commit, "pmuse_opt"],
                               cwd=ROOT, check=True, capture_output=True,
                               text=True).stdout.split()
    keep = [n for n in names if n.endswith(".py") and (
        (n.startswith(PACKAGES) and n.count("/") == 2)
        or n in {"pmuse_opt/" + m for m in MODULES})]
    # the monitor's compiled kernels lived in kernels/ once; they serve the monitor
    return sorted(n for n in keep if n != "pmuse_opt/kernels/monitor.py")


def read(name, commit=None):
    if commit is None:
        return (ROOT / name).read_text()
    return subprocess.run(["git", "show", f"{commit}:{name}"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout


def classify(source):
    """(lines, docstring, comment, blank, code) line counts of one module."""
    lines = source.splitlines()
    doc, comment = set(), set()
    previous = None
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        starts_statement = previous is None or previous.type in (
            tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.NL)
        if tok.type == tokenize.STRING and starts_statement:
            doc.update(range(tok.start[0], tok.end[0] + 1))
        if tok.type == tokenize.COMMENT and tok.line.strip().startswith("#"):
            comment.add(tok.start[0])
        if tok.type not in (tokenize.NL, tokenize.COMMENT):
            previous = tok
    blank = sum(1 for line in lines if not line.strip())
    return len(lines), len(doc), len(comment), blank, len(lines) - len(doc) - len(comment) - blank


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at", default=None, help="a commit (default: the work tree)")
    args = parser.parse_args(argv)
    total = [0] * 5
    print(f"{'file':42s} {'lines':>6s} {'doc':>5s} {'comm':>5s} {'blank':>5s} {'code':>5s}")
    for name in core_files(args.at):
        row = classify(read(name, args.at))
        total = [a + b for a, b in zip(total, row)]
        print(f"{name:42s} " + " ".join(f"{v:5d}" for v in row))
    print(f"{'total':42s} " + " ".join(f"{v:5d}" for v in total))


if __name__ == "__main__":
    main()
