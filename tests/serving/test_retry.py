"""The robot's resending (``serving.retry``): which errors are resent, the waits, the bound,
and the lines said. The client is a scripted stand-in for openpi's (its ``infer`` raises the
``RuntimeError`` openpi's client raises on a text frame); time is a fake clock."""

from __future__ import annotations

import pytest

from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.serving import retry, wire
from byovla_jax.serving.server import ERROR_PREFIX

DOWN = f"Error in inference server:\n{ERROR_PREFIX}{wire.UNAVAILABLE}, the episode is kept: gone"


class Scripted:
    """A client whose ``infer`` answers from ``script``: an exception is raised, else returned;
    it records every observation sent."""

    def __init__(self, *script):
        self.script, self.sent = list(script), []

    def infer(self, obs):
        self.sent.append(obs)
        out = self.script.pop(0)
        if isinstance(out, BaseException):
            raise out
        return out


class Clock:
    """A fake monotonic clock that only ``sleep`` advances."""

    def __init__(self):
        self.now, self.sleeps = 100.0, []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += s


def _infer(client, total_s, clock, said):
    return retry.infer(
        client,
        {"prompt": "x"},
        retry.Retry(total_s=total_s, first_s=0.5, max_s=2.0),
        what="call 3",
        say=said.append,
        sleep=clock.sleep,
        clock=clock,
    )


def test_the_same_observation_is_resent_with_doubling_capped_waits_until_answered():
    client = Scripted(*[RuntimeError(DOWN)] * 4, {"actions": 1})
    clock, said = Clock(), []
    assert _infer(client, 60, clock, said) == {"actions": 1}
    assert clock.sleeps == [0.5, 1.0, 2.0, 2.0]
    assert len(client.sent) == 5 and all(o is client.sent[0] for o in client.sent)
    assert len(said) == 4 and all("\n" not in line for line in said)
    assert said[0] == (
        f"call 3: the policy is unavailable (try 1, 0.0 of 60 s); resending in 0.5 s: "
        f"Error in inference server: {ERROR_PREFIX}{wire.UNAVAILABLE}, the episode is kept: gone"
    )
    assert said[3].startswith("call 3: the policy is unavailable (try 4, 3.5 of 60 s);")


def test_the_total_wait_is_bounded_then_policy_unavailable():
    client = Scripted(*[RuntimeError(DOWN)] * 10)
    clock, said = Clock(), []
    with pytest.raises(PolicyUnavailable, match=r"call 3: .* after 5 tries over 4.0 s"):
        _infer(client, 4.0, clock, said)
    assert clock.sleeps == [0.5, 1.0, 2.0, 0.5]  # the last wait cut to the budget
    assert len(said) == 4 and len(client.sent) == 5


def test_no_budget_means_the_first_unavailable_reply_is_final():
    client = Scripted(RuntimeError(DOWN), {"actions": 1})
    clock, said = Clock(), []
    with pytest.raises(PolicyUnavailable, match="after 1 tries"):
        _infer(client, 0, clock, said)
    assert said == [] and clock.sleeps == [] and len(client.sent) == 1


@pytest.mark.parametrize(
    "error",
    [
        RuntimeError(f"Error in inference server:\n{ERROR_PREFIX}bad request: no prompt"),
        ConnectionResetError("the middlebox went away"),
    ],
)
def test_any_other_error_is_raised_at_once(error):
    client = Scripted(error, {"actions": 1})
    clock, said = Clock(), []
    with pytest.raises(type(error), match=str(error).splitlines()[-1]):
        _infer(client, 60, clock, said)
    assert said == [] and clock.sleeps == [] and len(client.sent) == 1


def test_retry_settings_are_checked():
    with pytest.raises(ValueError, match="0 < first_s <= max_s"):
        retry.Retry(total_s=10, first_s=2.0, max_s=1.0)
    with pytest.raises(ValueError, match="total_s >= 0"):
        retry.Retry(total_s=-1)
