"""mavlink_io keeps pymavlink's unused MAVLink 1 'all' dialect out of the process with a
placeholder module. Rule: the placeholder looks to the rest of the process like a module that
lacks the name asked for (AttributeError), so code that walks sys.modules with hasattr() or
inspect.getmodule() — torch does at import — still works after mavlink_io is imported. The
bug this pins: torch failed to import in any process that imported mavlink_io first.
"""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

import mavlink_io._mav  # noqa: F401  (installs the placeholder)


def test_the_placeholder_answers_hasattr_and_getmodule_like_a_module():
    placeholder = sys.modules["pymavlink.dialects.v10.all"]
    assert not hasattr(placeholder, "__file__")
    assert not hasattr(placeholder, "MAVLink")
    with pytest.raises(AttributeError, match="not loaded"):
        _ = placeholder.MAVLink
    # getmodule() runs hasattr(module, "__file__") over every entry of sys.modules.
    assert inspect.getmodule(test_the_placeholder_answers_hasattr_and_getmodule_like_a_module)


def test_torch_imports_after_mavlink_io():
    pytest.importorskip("torch")
    out = subprocess.run(
        [sys.executable, "-c", "import mavlink_io._mav, torch; print(torch.zeros(1).sum().item())"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "0.0"
