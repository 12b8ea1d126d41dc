"""What the robot fleet's forkserver does once, before it forks any robot
(swarm.orchestrator.emulate.launch): each forked robot inherits it instead of paying it.

- the robot module (numpy, msgpack, zenoh), and the launcher's own module, whose
  ``_robot_main`` is every robot's target: a robot would otherwise import it, and compile
  it where no ``.pyc`` is written (a fresh checkout, ``PYTHONDONTWRITEBYTECODE``);
- the two values every hello carries: the installed version (a scan of ``sys.path`` and
  a parse of the package's metadata) and the numerics fingerprint.

Measured with ``strace -f -e trace=openat`` on ``swarm up``: before, a robot opened about 20
files before its hello (the launcher's sources, the metadata, the ``email`` parser's
modules); now only /proc and cgroup files (Zenoh sizing its runtime, the unlinger).
"""

from __future__ import annotations

import swarm.orchestrator.emulate.launch  # noqa: F401 - the robots' target's module
import swarm.robot.process  # noqa: F401 - the robot itself
from swarm.environment.model.numerics import fingerprint
from swarm.environment.wire.protocol import software_version

fingerprint()  # both cached: computed here, once, for every robot forked
software_version()
