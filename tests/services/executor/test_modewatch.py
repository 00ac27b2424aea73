"""services.executor.modewatch: MANUAL is requested again only for the HOLD a link outage
left behind (the autopilot's GCS failsafe), never for an operator's HOLD."""

from __future__ import annotations

from services.executor.modewatch import ModeWatch


def test_a_hold_after_a_link_loss_is_undone_until_manual_comes_back() -> None:
    w = ModeWatch(status_timeout_s=3.0, retry_s=2.0, give_up_s=30.0)
    assert w.on_status(0.0, True, "MANUAL", True) is None and not w.due(0.0)
    assert w.on_status(1.0, True, "MANUAL", False) is None  # link lost
    assert w.outage and not w.due(1.5)  # nothing to do while the link is down
    assert w.on_status(6.0, True, "HOLD", True) is None  # back, in the failsafe's HOLD
    assert w.due(6.0) and not w.due(7.0) and w.due(8.1)  # every retry_s
    assert w.on_status(9.0, True, "MANUAL", True) == "restored"
    assert not w.outage and not w.due(20.0)


def test_an_operators_hold_is_never_undone() -> None:
    w = ModeWatch()
    w.on_status(0.0, True, "MANUAL", True)
    w.on_status(1.0, True, "HOLD", True)  # the operator, link up
    assert not w.due(1.0) and not w.outage
    w.on_status(2.0, True, "HOLD", False)  # then an outage: HOLD was the mode before it
    assert w.on_status(8.0, True, "HOLD", True) is None  # nothing to undo, nothing to say
    assert not w.due(8.0) and not w.outage
    # An outage that left MANUAL as it was (the router down, the bridge's heartbeats to the
    # autopilot never stopped) ends silently too.
    w.on_status(9.0, True, "MANUAL", True)
    w.on_status(10.0, True, "MANUAL", False)
    assert w.on_status(12.0, True, "MANUAL", True) is None and not w.outage
    # A recovery under way that the operator ends with another mode: cancelled.
    w.on_status(13.0, True, "MANUAL", False)
    assert w.on_status(15.0, True, "HOLD", True) is None and w.due(15.0)
    assert w.on_status(16.0, True, "AUTO", True) == "cancelled" and not w.due(16.0)


def test_a_silent_bridge_is_an_outage_and_a_disarmed_boat_is_left_alone() -> None:
    w = ModeWatch(status_timeout_s=3.0)
    w.on_status(0.0, True, "MANUAL", True)
    assert not w.check(2.9) and w.check(3.1)  # no status for longer than the timeout
    assert w.on_status(5.0, True, "HOLD", True) is None and w.due(5.0)
    w2 = ModeWatch(status_timeout_s=3.0)
    w2.on_status(0.0, True, "MANUAL", True)
    assert w2.on_status(10.0, False, "HOLD", True) is None  # gap, came back disarmed
    assert not w2.outage and not w2.due(10.0)


def test_the_recovery_gives_up_after_its_time() -> None:
    w = ModeWatch(retry_s=2.0, give_up_s=10.0)
    w.on_status(0.0, True, "MANUAL", True)
    w.on_status(1.0, True, "MANUAL", False)
    asked = []
    for i in range(20, 160, 5):  # the bridge says HOLD at 2 Hz; MANUAL never comes back
        t = i / 10.0
        w.on_status(t, True, "HOLD", True)
        if w.due(t):
            asked.append(t)
        if w.gave_up(t):
            break
    assert asked == [2.0, 4.0, 6.0, 8.0, 10.0, 12.0] and t == 12.5
    assert not w.outage and not w.gave_up(13.0)  # once
    w.on_status(13.0, True, "HOLD", True)
    assert not w.due(13.0)
