"""The CLI's argv handling: '--foxglove' alone stands for the loopback default."""

from __future__ import annotations

import pytest

from swarm.orchestrator.cli.swarm import with_optional_values
from swarm.orchestrator.emulate.foxglove import DEFAULT_BIND


@pytest.mark.parametrize(
    "argv,expected",
    [
        (["up", "--foxglove"], ["up", "--foxglove", DEFAULT_BIND]),
        (["up", "--foxglove", "--quiet"], ["up", "--foxglove", DEFAULT_BIND, "--quiet"]),
        (["up", "--foxglove", "0.0.0.0:9000"], ["up", "--foxglove", "0.0.0.0:9000"]),
        (["up", "--foxglove=127.0.0.1:0"], ["up", "--foxglove=127.0.0.1:0"]),
        (["up", "--quiet"], ["up", "--quiet"]),
    ],
)
def test_foxglove_alone_takes_the_loopback_default(argv, expected):
    assert with_optional_values(argv) == expected
    assert DEFAULT_BIND == "127.0.0.1:8765"
