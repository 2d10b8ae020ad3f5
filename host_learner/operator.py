"""The person at the rig, for what a rig cannot do by itself.

The simulated rig moves its carriage between scenes (the leg in the air, the foot on the
belt) and strikes the limb on request. A hardware rig offers neither: the `scene` and
`perturbation` run options are absent from its hello. A run that wants one is then
never sent as if the rig had done it: before the run, the operator is asked to raise or
lower the carriage (once at each change of scene), or is counted down to a strike by
hand and rung a terminal bell. `--yes` skips the questions (a script that sets the
carriage by other means); without it and without a terminal, the experiment is refused
before anything is made.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

from host_learner.errors import LearnerError

#: What the operator does to put the leg in each scene of the simulated rig.
PLACEMENTS = {
    "air": "raise the carriage so that the foot hangs clear of the belt",
    "treadmill": "lower the carriage so that the foot rests on the belt",
}
COUNTDOWN_S = 3  #: seconds counted down before a run struck by hand
BELL = "\a"


class Operator:
    """Asks for what the rig lacks, before the runs that need it."""

    def __init__(self, features: Mapping[str, Any], *, yes: bool, out: TextIO | None = None,
                 ask: Callable[[str], str] = input,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.scenes = "scene" in features
        self.yes = yes
        self.out = out or sys.stderr
        self.ask, self.sleep = ask, sleep
        self.scene: str | None = None  #: the scene the operator last put the leg in

    @classmethod
    def for_rig(cls, hello: Mapping[str, Any], *, yes: bool) -> Operator:
        """The operator of the daemon whose hello reply is `hello`; refused (LearnerError)
        when the rig has no scenes and nobody can answer (no terminal, no --yes)."""
        operator = cls(hello.get("features", {}), yes=yes)
        if not operator.scenes and not yes and not sys.stdin.isatty():
            raise LearnerError(f"the {hello.get('rig', 'daemon')} rig has no scenes, so the operator is "
                               "asked to raise or lower the carriage between the air and the belt: "
                               "run in a terminal, or pass --yes if it is set by other means")
        return operator

    def place(self, scene: str | None) -> None:
        """Before a run in `scene` on a rig without scenes: ask for it when it changes."""
        if self.scenes or scene is None or scene == self.scene:
            return
        doing = PLACEMENTS.get(scene, f"put the leg in the {scene!r} scene")
        if self.yes:
            print(f"scene {scene}: {doing} (--yes: not asked)", file=self.out, flush=True)
        else:
            self.ask(f"The rig has no scenes: {doing}, then press Enter… ")
        self.scene = scene

    def strike(self, label: str, window_s: tuple[float, float]) -> None:
        """Before a run the operator strikes by hand: the window (s after the run starts),
        a countdown of COUNTDOWN_S seconds and a bell as the run starts."""
        start, end = window_s
        print(f"{label}: strike the limb by hand {start:.2f}–{end:.2f} s after the bell",
              file=self.out, flush=True)
        for left in range(COUNTDOWN_S, 0, -1):
            print(f"  {left}…", file=self.out, flush=True)
            self.sleep(1.0)
        print(f"  now {BELL}", file=self.out, flush=True)
