"""A policy of the user's own, named on the command line as ``--ckpt package.module:factory``.

The module is imported (from ``sys.path``: the current directory, ``PYTHONPATH``, installed packages),
``factory`` is called with no arguments, and what it returns must have ``reset(env, task, instruction)``
and ``act(env, keystep, step)`` (docs/POLICIES.md). This runs the user's code, by design: it names code
to import, not data to read. Anything wrong is a :class:`PolicySpecError` whose text is one line saying
what to do.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

# package.module:factory (dotted names; the factory may be an attribute path such as Class.build)
_SPEC = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")
REQUIRED = ("reset", "act")
HINT = "see docs/POLICIES.md"


class PolicySpecError(RuntimeError):
    """A ``module:factory`` that cannot give a policy; printed as one line."""


def is_policy_spec(spec: str) -> bool:
    """True for ``package.module:factory`` (a checkpoint is a file path and has no such form)."""
    return bool(_SPEC.match(spec)) and not Path(spec).exists()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def load_policy(spec: str):
    """Import ``module``, call ``factory()``, check the result has ``reset`` and ``act``; return it."""
    module_name, _, attr = spec.partition(":")
    try:
        obj = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - any import failure is the user's module: say so in one line
        raise PolicySpecError(f"--ckpt {spec}: cannot import {module_name} ({_first_line(exc)}); put the folder "
                              f"that holds it on PYTHONPATH (PYTHONPATH=DIR python -m eval.mtmv ...) or "
                              f"install it; {HINT}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PolicySpecError(f"--ckpt {spec}: {module_name} has no {attr}; name a function (or class) "
                                  f"in it that returns your policy; {HINT}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise PolicySpecError(f"--ckpt {spec}: {attr} is a {type(obj).__name__}, not a function to call; {HINT}")
    try:
        policy = obj()
    except Exception as exc:  # noqa: BLE001 - the user's factory failed: one line, not our traceback
        raise PolicySpecError(f"--ckpt {spec}: {attr}() raised {_first_line(exc)}; it is called with no "
                              f"arguments; {HINT}") from None
    missing = [m for m in REQUIRED if not callable(getattr(policy, m, None))]
    if missing:
        raise PolicySpecError(f"--ckpt {spec}: {attr}() returned a {type(policy).__name__} without "
                              f"{' and '.join(m + '()' for m in missing)}; return an object with "
                              f"reset(env, task, instruction) and act(env, keystep, step); {HINT}")
    return policy


def source_sha256(spec: str) -> str | None:
    """sha256 of the module's source file (a resumed evaluation checks it), or None without one."""
    import hashlib

    module = importlib.import_module(spec.partition(":")[0])
    path = getattr(module, "__file__", None)
    return hashlib.sha256(Path(path).read_bytes()).hexdigest() if path and Path(path).is_file() else None
