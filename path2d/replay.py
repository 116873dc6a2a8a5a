"""Replay a trained path2d policy, acting from images only.

    python -m path2d.replay models/path2d/pretrained.pth --episodes 15 --seed 0 --plot errors.png
"""

from common.replay import replay_main
from path2d.task import TASK

if __name__ == "__main__":
    replay_main(TASK, __doc__.splitlines()[0], prog="python -m path2d.replay")
