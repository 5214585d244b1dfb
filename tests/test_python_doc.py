"""docs/PYTHON.md's snippets run as written, in order, in one namespace, and print what it says."""

import contextlib
import io
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "PYTHON.md"


def snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_python_doc_snippets_run_and_print_what_the_doc_says():
    blocks = snippets()
    assert len(blocks) == 5
    namespace: dict = {}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        for block in blocks:
            exec(compile(block, str(DOC), "exec"), namespace)  # noqa: S102 - the doc's own code
    lines = printed.getvalue().splitlines()
    assert lines[0] == "OpenDrawer-v1" and lines[1] == "task_defs:OpenDrawer-v1"
    # the outputs the doc's comments state, each as a printed line
    for want in ("2 open the top drawer", "(1, 25) (8,)", "0.0 False False", "(128, 128, 3) (128, 128) (128, 128, 3)",
                 "(7,) 1.0", "linear True False", "True success 3"):
        assert want in lines, (want, lines)
        assert any(f"# {want}" in block for block in blocks), want
    assert namespace["row"]["success"] is True and namespace["report"].planner == "linear"
