"""The package's small error hierarchy."""


class AcbbError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(AcbbError, ValueError):
    """A configuration value is missing, unknown or impossible.

    ``key`` names the offending key (dotted for nested keys) so that the
    message a user sees always points at the line to fix.
    """

    def __init__(self, key, message, source=None):
        self.key = key
        self.source = source
        where = f' in {source}' if source else ''
        super().__init__(f'{key}{where}: {message}')


class ReplayError(AcbbError):
    """A bag cannot be replayed: missing, unreadable, without the inputs, or with wrong types."""
