"""Taking the messages queued on a subscription in one callback (rclpy only, no other imports).

An rclpy executor dispatch costs about 100-200 us of Python per message, a
direct take about 10 us: a callback that drains its queue lets a Python node
keep up with kHz topics (a 5 kHz load flood) while its timers still run.
"""

#: Most messages one callback takes from its queue after the one it was given:
#: 0.1 s of a 5 kHz topic, so other callbacks still run at least every ~10 ms
#: (500 takes of ~10-20 us each).
MAX_DRAIN = 500


def drain(subscription, handle, limit=MAX_DRAIN):
    """
    Take up to ``limit`` more messages waiting on ``subscription``; ``handle(msg, info)`` each.

    ``msg`` is what the subscription's callback would get (serialized bytes
    for a raw subscription), ``info`` the rmw message info dict. Returns how
    many were taken.
    """
    taken = 0
    while taken < limit:
        item = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if item is None:
            break
        handle(*item)
        taken += 1
    return taken
