"""
A :class:`~acbb_ros.schema.Schema` as ROS parameters: declared with descriptors, checked once.

Both nodes use it: every setting becomes a parameter whose descriptor carries
the description with the unit, the range, the choices and ``read_only``; a
start-up value rclpy refuses is explained in the schema's words; a start-up
override of a name no setting has (a typo in a params file or on the command
line, which rclpy would silently ignore) is an error with a suggestion.
"""

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException

from acbb_ros.errors import ConfigError

#: Parameters rclpy declares itself on every node.
FOREIGN_PARAMETERS = ('use_sim_time', 'start_type_description_service')
#: Prefixes of parameters rclpy's own features declare (QoS overrides).
FOREIGN_PREFIXES = ('qos_overrides.',)


def descriptor(setting):
    """Return the ParameterDescriptor of ``setting`` (description, range, choices, read-only)."""
    text = setting.description
    constraints = []
    if setting.choices:
        choices = ', '.join(map(str, setting.choices))
        text += f' [one of: {choices}]'
        constraints.append(f'one of: {choices}')
    if setting.positive:
        constraints.append('> 0')
    if not setting.dynamic:
        text += ' (read-only)'
    d = ParameterDescriptor(
        name=setting.name,
        description=text,
        read_only=not setting.dynamic,
        additional_constraints='; '.join(constraints),
    )
    if setting.minimum is not None and setting.maximum is not None:
        if setting.kind is float:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(setting.minimum), to_value=float(setting.maximum), step=0.0
                )
            ]
        elif setting.kind is int:
            d.integer_range = [
                IntegerRange(
                    from_value=int(setting.minimum), to_value=int(setting.maximum), step=1
                )
            ]
    return d


def overrides(node):
    """Return the start-up values (command line, params files) rclpy holds for ``node``."""
    # rclpy (Jazzy) keeps them in a private attribute and has no public
    # accessor; without it the unknown-name check is skipped, nothing else.
    return getattr(node, '_parameter_overrides', None) or {}


def reject_unknown_overrides(node, schema):
    """Raise ConfigError for a start-up override that names no setting of ``schema``."""
    for name in sorted(overrides(node)):
        if name in schema or name in FOREIGN_PARAMETERS or name.startswith(FOREIGN_PREFIXES):
            continue
        raise ConfigError(name, schema.unknown_message(name, 'parameter'))


def declare_settings(node, schema):
    """
    Declare every setting of ``schema`` on ``node``; return {name: value}, each checked.

    Raises ConfigError naming the parameter for an unknown override, a value
    rclpy refuses (wrong type, outside the range) or one the schema refuses.
    """
    reject_unknown_overrides(node, schema)
    for setting in schema:
        try:
            node.declare_parameter(setting.name, setting.default, descriptor(setting))
        except ParameterException as exc:
            override = overrides(node).get(setting.name)
            if override is not None:
                setting.check(override.value, strict=True)  # the schema's reason
            raise ConfigError(
                setting.name,
                f'{exc} (expected a {setting.type_name}, e.g. {setting.default!r})',
            ) from exc
    return {s.name: s.check(node.get_parameter(s.name).value) for s in schema}


def changed_values(schema, parameters):
    """{name: value} of the parameters of a set request that belong to ``schema``, each checked."""
    return {p.name: schema[p.name].check(p.value) for p in parameters if p.name in schema}
