"""Who acts at each collection step, and which steps are labelled: DAgger's collection schemes.

The report's DAgger lets the beta-mixture of expert and student act (blending their actions;
--mixing switch lets the expert act with probability beta instead) and labels every visited
state. Its own listed weakness is that a poor early student then rarely reaches the late phases
of a task (on the Franka: lowering the cube and letting go), so D holds few of those states.
Two schemes from the literature keep the student's states but still reach every phase:

- the gated expert, the oracle form of HG-DAgger (Kelly et al. 2019), SafeDAgger (Zhang & Cho
  2017) and EnsembleDAgger (Menda et al. 2019): when the action about to be executed strays from
  the expert's by more than a threshold, the expert takes over for a few steps, then hands back;
  with a drift limit, also when the student's last steps, each within the threshold, add up to
  more than the limit away from the expert's (a student hovering where it should go on);
- expert roll-in: each episode begins with the expert driving for a random number of steps
  (drawn from the episode's seed), then the mixture drives, so the student's states start from
  anywhere along the expert's path, as in the roll-in of SEARN-style and AggreVaTe-style learners.

And one in which the robot asks for help, so that the expert need not watch: ThriftyDAgger's
novelty (Hoque et al. 2021), where the policy's heads disagree more than on all but a target
share of the states seen so far, with LazyDAgger's hysteresis in handing back (RobotGate).

A `Gate` is the one seam: per episode `reset(seed)`, per step `gate(proposed, expert_action)`
returns a `Turn` saying whether the expert acts instead of the proposed action and whether the
step is labelled. A person at the keys is another gate of the same shape.

Every scheme labels each step it plays, whoever drives, as DAgger does. `--labels expert` keeps
only the labels of the steps the expert drives alone (HG-DAgger's rule, which a person's gate
follows by nature), so that the oracle's effort is counted as a person's would be.
"""

from __future__ import annotations

import bisect
from collections import deque
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

if TYPE_CHECKING:
    from common.settings import CollectionSettings


class StopCollection(Exception):
    """Raised by a gate to end a collection early (a person quit); what was labelled so far is kept."""


class Turn(NamedTuple):
    """What happens at one collection step."""

    expert_acts: bool  # the expert's action is executed, not the proposed (beta-mixed) one
    labelled: bool  # the step's image and the expert's action go into D
    takes_over: bool = False  # a takeover starts at this step: the gate fired, or a roll-in began


class Gate(Protocol):
    """Decides, step by step, who acts and whether the step is labelled."""

    def reset(self, seed: int) -> None:
        """Start an episode whose env was reset with `seed`."""

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        """The turn at a step where the mixture proposes `proposed` and the expert would take `expert_action`."""


class NoGate:
    """The report's DAgger: the mixture always acts and every step is labelled."""

    def reset(self, seed: int) -> None:
        pass

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        return Turn(expert_acts=False, labelled=True)


def expert_drives(expert_acts: bool, proposed: np.ndarray, expert_action: np.ndarray) -> bool:
    """Whether the expert drives a step alone: a gate hands it the step, or the mixture is its own action.

    The mixture is the expert's own where beta is 1 (behaviour cloning, or the first iteration of
    an exponential schedule) or where the switch coin chose the expert.
    """
    return expert_acts or bool(np.array_equal(proposed, expert_action))


def action_distance(a: np.ndarray, b: np.ndarray, bound: np.ndarray) -> float:
    """The largest difference of one action component, as a fraction of that component's bound.

    The largest component, not the norm, so that a gripper command of the wrong sign (a
    difference of 2 bounds) fires the gate as surely as a move in the wrong direction.
    """
    return float(np.max(np.abs(np.asarray(a, dtype=np.float64) - b) / bound))


class DistanceGate:
    """The expert takes over for `hold` steps whenever the proposed action is farther than `threshold`,
    or, with a drift limit, whenever the proposed actions of the last `window` steps add up to more than
    `drift` away from the expert's.

    Under blend mixing the proposed action is beta a* + (1 - beta) a_hat, so the distance is
    (1 - beta) times the student's own: a mostly-expert mixture needs a larger error to fire.
    Under switch mixing it is the student's own distance on the steps the student drew, and 0
    on the expert's.

    The drift limit catches a student whose every step errs by less than `threshold` the same
    way, as one that hovers over a spot it never reaches: summed, its errors are where it is
    going astray. A person watching would take over there, long before its episode runs out.

    Args:
        threshold: in units of the action bound (see action_distance), > 0.
        hold: steps the expert keeps acting once the gate fires, the firing step included.
        bound: the action space's upper bound per component.
        drift: the largest summed difference of one component over `window` steps the student drives in
            a row, in units of its bound (see action_distance); 0: no drift limit.
        window: how many of the student's last steps the drift sums.
    """

    def __init__(self, threshold: float, hold: int, bound: np.ndarray, drift: float = 0.0, window: int = 1) -> None:
        self.threshold, self.hold, self.bound = threshold, hold, np.asarray(bound, dtype=np.float64)
        self.drift, self.window = drift, window
        self.left = 0  # steps of the current takeover still to come
        self.errors: deque[np.ndarray] = deque(maxlen=window)  # the student's last differences from the expert

    def reset(self, seed: int) -> None:
        self.left = 0
        self.errors.clear()

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        strays = action_distance(proposed, expert_action, self.bound) > self.threshold
        fires = self.left == 0 and (strays or self._drifts(proposed, expert_action))
        if fires:
            self.left = self.hold
            self.errors.clear()
        if self.left > 0:
            self.left -= 1
            return Turn(expert_acts=True, labelled=True, takes_over=fires)
        return Turn(expert_acts=False, labelled=True)

    def _drifts(self, proposed: np.ndarray, expert_action: np.ndarray) -> bool:
        if not self.drift:
            return False
        self.errors.append(np.asarray(proposed, dtype=np.float64) - expert_action)
        return len(self.errors) == self.window and action_distance(sum(self.errors), 0.0, self.bound) > self.drift


class RollIn:
    """The expert drives each episode's first k steps, k uniform in 0..max_steps from the episode's seed; then `then`.

    Args:
        then: the gate after the roll-in.
        max_steps: the longest roll-in.
        labelled: whether the roll-in's steps go into D.
    """

    def __init__(self, then: Gate, max_steps: int, labelled: bool) -> None:
        self.then, self.max_steps, self.labelled = then, max_steps, labelled
        self.left = self.length = 0

    def reset(self, seed: int) -> None:
        # A stream of its own, so the collection's other draws are those of a run without roll-in.
        self.left = self.length = int(np.random.default_rng([seed, 0x5011]).integers(0, self.max_steps + 1))
        self.then.reset(seed)

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        if self.left > 0:
            self.left -= 1
            return Turn(expert_acts=True, labelled=self.labelled, takes_over=self.left == self.length - 1)
        return self.then(proposed, expert_action)


class ExpertStepsOnly:
    """`then`'s turns, with only the steps the expert drives alone labelled (`--labels expert`).

    Args:
        then: the gate that decides who acts.
    """

    def __init__(self, then: Gate) -> None:
        self.then = then

    def reset(self, seed: int) -> None:
        self.then.reset(seed)

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        turn = self.then(proposed, expert_action)
        return turn._replace(labelled=turn.labelled and expert_drives(turn.expert_acts, proposed, expert_action))


class RequestRate:
    """Whether a state's score is among the highest `rate` share of the scores seen so far, itself included.

    For scores drawn alike from state to state, it says yes at close to `rate` of them; to scores all
    alike, never.
    """

    def __init__(self, rate: float) -> None:
        self.rate, self.seen = rate, []  # sorted

    def __call__(self, score: float) -> bool:
        bisect.insort(self.seen, score)
        at_least = len(self.seen) - bisect.bisect_left(self.seen, score)  # itself and any as high: ties never ask
        return at_least <= self.rate * len(self.seen)


class RobotGate:
    """The robot asks for help where the policy's heads disagree (ThriftyDAgger's novelty); the expert
    takes over, and hands back once the student's action has agreed with its own for `hold` steps in a row.

    The threshold is a running one: a state is novel when its novelty is among the highest `rate`
    share of those of the states seen so far in this collection (RequestRate), so that requests
    come at about that rate whatever the novelty's scale, which changes as the policy learns.
    Agreement is `action_distance` within `agree`; needing it `hold` times in a row, the expert
    does not hand back on one lucky step (LazyDAgger's hysteresis, Hoque et al. 2021).

    With a risk head, it also asks where the predicted probability that the episode fails from here
    is among the highest share of those seen so far (ThriftyDAgger's risk), each at half the rate.

    Args:
        rate: the share of states at which it asks, in (0, 1).
        hold: agreeing steps in a row before it hands back.
        bound: the action space's upper bound per component.
        agree: the action distance within which the student agrees with the expert.
        risk: the student has a risk head, whose failure probabilities `observe` is given.
    """

    def __init__(self, rate: float, hold: int, bound: np.ndarray, agree: float = 0.1, risk: bool = False) -> None:
        self.rate, self.hold, self.bound, self.agree = rate, hold, np.asarray(bound, dtype=np.float64), agree
        self.risk, self.driving, self.agreeing = risk, False, 0
        self.start()

    def start(self) -> None:
        """Begin a collection: no state seen, none asked about."""
        share = self.rate / 2 if self.risk else self.rate  # with a risk head, half the requests are its
        self.novel, self.risky, self.asking, self.asking_risky = RequestRate(share), RequestRate(share), False, False
        self.requests = self.risky_requests = 0  # those the expert answered (not those a roll-in passed over)

    def observe(self, novelty: float, failure: float | None = None) -> None:
        """The student's novelty at the state of the coming step, and with a risk head its probability of
        failing from there, from its actor, before the expert is asked: whether the robot asks for help
        there (`asking`), which a person's window shows."""
        novel = self.novel(novelty)  # every state seen counts towards the thresholds, the expert's too
        risky = failure is not None and self.risky(failure)
        self.asking = (novel or risky) and not self.driving
        self.asking_risky = self.asking and risky

    def reset(self, seed: int) -> None:
        self.driving, self.agreeing = False, 0

    def answered(self, person_drives: bool) -> None:
        """A person's window played the step (common/human.py): whether they drive it, which no request needs."""
        if self.asking and person_drives:
            self._count()
        self.asking, self.driving = False, person_drives

    def _count(self) -> None:
        self.requests += 1
        self.risky_requests += self.asking_risky

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        asking, self.asking = self.asking, False  # not where the student did not act (beta 1, a switch coin)
        if self.driving:
            agrees = action_distance(proposed, expert_action, self.bound) <= self.agree
            self.agreeing = self.agreeing + 1 if agrees else 0
            self.driving = self.agreeing < self.hold
            return Turn(expert_acts=True, labelled=True)
        if asking:
            self._count()
            self.driving, self.agreeing = True, 0
            return Turn(expert_acts=True, labelled=True, takes_over=True)
        return Turn(expert_acts=False, labelled=True)


def make_gate(settings: CollectionSettings, bound: np.ndarray, robot: RobotGate | None = None) -> Gate:
    """The gate `settings` describe, for an action space with upper bound `bound`; `robot`: the robot's, asking
    for help in place of the distance gate."""
    gate: Gate = NoGate()
    if robot is not None:
        gate = robot
    elif settings.gate_threshold:
        gate = DistanceGate(
            settings.gate_threshold, settings.gate_hold, bound, drift=settings.gate_drift, window=settings.gate_window
        )
    if settings.rollin_steps:
        gate = RollIn(gate, settings.rollin_steps, settings.rollin_labels)
    return ExpertStepsOnly(gate) if settings.labels == "expert" else gate
