"""Replay a trained franka_pick policy, acting from camera images only.

    python -m franka_pick.replay models/franka_pick/pretrained.pth --episodes 15 --seed 0 --plot errors.png
"""

from common.replay import replay_main
from franka_pick.task import TASK

if __name__ == "__main__":
    replay_main(TASK, __doc__.splitlines()[0], prog="python -m franka_pick.replay")
