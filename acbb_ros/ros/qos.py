"""The monitor's QoS contract (:mod:`acbb_ros.monitor.contract`) as rclpy profiles."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

from acbb_ros.monitor.contract import INPUT_QOS, OUTPUT_QOS

_RELIABILITY = {
    'reliable': ReliabilityPolicy.RELIABLE,
    'best_effort': ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY = {
    'volatile': DurabilityPolicy.VOLATILE,
    'transient_local': DurabilityPolicy.TRANSIENT_LOCAL,
}


def profile(reliability, durability, depth):
    """Return the keep-last QoSProfile of a contract entry ``(reliability, durability, depth)``."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=_RELIABILITY[reliability],
        durability=_DURABILITY[durability],
    )


def output_profile(topic):
    """QoSProfile of the publisher of output ``topic`` (``'ball_states'``, ``'/diagnostics'``)."""
    return profile(*OUTPUT_QOS[topic])


def input_profile(topic):
    """QoSProfile of the subscription of input ``topic`` (``'speed'``, ``'load'``, ...)."""
    return profile(*INPUT_QOS[topic])


def overridable():
    """
    QoS overriding options for an input subscription.

    With them rclpy declares the read-only parameters
    ``qos_overrides.<fully qualified topic>.subscription.{history, depth,
    reliability, durability}`` and applies their start-up values (params file
    or ``-p``) to the subscription.
    """
    return QoSOverridingOptions.with_default_policies()
