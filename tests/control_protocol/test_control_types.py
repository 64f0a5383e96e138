"""protocol.md names exactly the keys of the typed results (control_protocol/types.py), so the page
and the types cannot drift apart. (mypy checks that agent_client/worker.py builds them complete.)"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from control_protocol.types import ConnectInfo, RewardIngredients, StepResult, WorkerState

pytestmark = pytest.mark.fast

PROTOCOL = (Path(__file__).resolve().parents[2] / "protocol.md").read_text()
SECTION = PROTOCOL[PROTOCOL.index("## Control protocol"):]


def _names(text: str) -> set[str]:
    return set(re.findall(r"`([a-z_][a-z0-9_]*)`", text))


def _result_cell(method: str) -> str:
    row = re.search(rf"^\| `{method}` \|.*$", SECTION, re.M)
    assert row, f"protocol.md lost the {method} row of the methods table"
    return row.group(0).strip("|").split("|")[2]


def test_connect_result_keys() -> None:
    assert _names(_result_cell("Connect")) == ConnectInfo.__required_keys__


def test_state_keys() -> None:
    m = re.search(r"\*\*State\*\*(.*?)\n\n", SECTION, re.S)
    assert m, "protocol.md lost its **State** paragraph"
    named = _names(m.group(1))
    assert WorkerState.__required_keys__ <= named, sorted(WorkerState.__required_keys__ - named)
    # The paragraph also names the Connect fields that order its arrays.
    assert named - WorkerState.__required_keys__ == {"joint_names", "frp_names"}


def test_step_result_is_the_state_plus_cycles_run() -> None:
    assert StepResult.__required_keys__ - WorkerState.__required_keys__ == {"cycles_run"}
    assert "cycles_run" in _names(_result_cell("Step"))


def test_reward_ingredient_keys() -> None:
    assert _names(_result_cell("GetReward")) == RewardIngredients.__required_keys__
