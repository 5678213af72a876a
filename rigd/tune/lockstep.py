"""Several searches, one batched objective: the restarts of a group run in lockstep.

The batched simulation costs less per candidate the more candidates it carries
(measured on 2 cores: 72 candidates 0.90 s, 288 candidates 2.15 s, 1.7× the
throughput), so the restarts of a group share each evaluation: every restart runs
its own differential evolution in a thread, and its objective waits until each
live restart of the group has handed in its population; the last to arrive
evaluates them all in one call and hands each its share.

The result of a restart does not depend on its companions: a candidate's cost is a
function of that candidate and its bound alone (the batch's arrays are element-wise, and its
sensor noise is drawn per model variant, not per candidate), so grouping changes
the speed only. ``test_the_same_seed_gives_the_same_gains_however_many_jobs``
holds the suite to that.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from rigd.tune.batch import Arr

T = TypeVar("T")


class Lockstep:
    """The meeting point of ``members`` searches that evaluate one batch together."""

    def __init__(self, evaluate: Callable[[Arr, Arr], Arr], members: int) -> None:
        self._evaluate = evaluate  # (S, P) candidates, (S,) bounds → (S,) costs
        self._live = members
        self._pending: dict[int, tuple[Arr, Arr]] = {}
        self._done: dict[int, Arr | BaseException] = {}
        self._cv = threading.Condition()

    def cost(self, member: int, x: Arr, bound: Arr) -> Arr:
        """Member ``member``'s candidates ``x`` (S, P), each within its ``bound``
        (objective.cost's), costed with the others'."""
        with self._cv:
            self._pending[member] = (x, bound)
            self._run_if_complete()
            self._cv.wait_for(lambda: member in self._done)
            out = self._done.pop(member)
        if isinstance(out, BaseException):
            raise out
        return out

    def leave(self) -> None:
        """A member is finished: the others no longer wait for it."""
        with self._cv:
            self._live -= 1
            self._run_if_complete()

    def _run_if_complete(self) -> None:
        if not self._pending or len(self._pending) < self._live:
            return
        members = sorted(self._pending)
        parts = [self._pending.pop(k) for k in members]
        try:
            costs = self._evaluate(
                np.concatenate([x for x, _ in parts]), np.concatenate([b for _, b in parts])
            )
            cuts = np.cumsum([x.shape[0] for x, _ in parts])[:-1]
            results: Sequence[Arr | BaseException] = np.split(costs, cuts)
        except Exception as exc:  # every waiting member sees the failure
            results = [exc] * len(members)
        self._done.update(zip(members, results, strict=True))
        self._cv.notify_all()


def run_lockstep(
    search: Callable[[Callable[[Arr, Arr], Arr], int], T],
    evaluate: Callable[[Arr, Arr], Arr],
    members: Sequence[int],
) -> list[T]:
    """``search(cost, member)`` for each member, each in its thread, their ``cost``
    calls batched through one :class:`Lockstep`; the results in ``members``' order."""
    meet = Lockstep(evaluate, len(members))
    results: dict[int, T] = {}
    errors: list[BaseException] = []

    def one(member: int) -> None:
        try:
            results[member] = search(lambda x, bound: meet.cost(member, x, bound), member)
        except BaseException as exc:  # re-raised in the caller's thread
            errors.append(exc)
        finally:
            meet.leave()

    threads = [threading.Thread(target=one, args=(m,), daemon=True) for m in members]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    return [results[m] for m in members]
