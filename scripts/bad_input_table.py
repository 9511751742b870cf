"""Regenerate docs/bad_input.md: run every bad-input case of tests/test_bad_input.py, record its message.

    python scripts/bad_input_table.py > docs/bad_input.md
"""

import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.test_bad_input import CASES, ROOT, workspace  # noqa: E402


class _Factory:
    def mktemp(self, name):
        return Path(tempfile.mkdtemp(prefix=name))


def main() -> None:
    ws = workspace.__wrapped__(_Factory())
    print("# Bad input and the error it gets\n")
    print("Each row is a case of `tests/test_bad_input.py` (the test checks the exit code, that stderr is")
    print("exactly one line, and that no file in the work folder changed). Regenerate with")
    print("`python scripts/bad_input_table.py > docs/bad_input.md`.\n")
    print("| bad input | command | exit | message |")
    print("|---|---|---|---|")
    for name, argv, _ in CASES:
        args = argv(ws)
        proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT)
        message = proc.stderr.strip().splitlines()[-1].replace(str(ws), "<ws>").replace("|", "\\|")
        command = "python " + " ".join(args).replace(str(ws), "<ws>")
        print(f"| {name} | `{command}` | {proc.returncode} | `{message}` |", flush=True)


if __name__ == "__main__":
    main()
