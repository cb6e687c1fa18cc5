"""The MuJoCo pick-and-pack cell: scene, robot, suction, episodes, sweeps, video, CLI.

Importing `cell` registers the physical episode with Gymnasium, `gymnasium.make(
"gopt_cell/PickAndPack-v0", ...)` (`cell.episode.env.PickAndPackEnv`): at once where Gymnasium is
imported already, else as it is imported (it brings numpy, which the CLI must not load before
it has set its environment, `cell.cli`).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from typing import Any

ENV_ID = "gopt_cell/PickAndPack-v0"


def _register(gymnasium: Any) -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="cell.episode.env:PickAndPackEnv")


class _OnGymnasiumImport(importlib.abc.MetaPathFinder):
    """Registers the env once `gymnasium` has been imported, wherever that import happens."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        load = spec.loader.exec_module

        def exec_module(module: Any) -> None:
            load(module)
            _register(module)

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


if "gymnasium" in sys.modules:
    _register(sys.modules["gymnasium"])
elif not any(isinstance(f, _OnGymnasiumImport) for f in sys.meta_path):
    sys.meta_path.insert(0, _OnGymnasiumImport())
