"""The error a bad input raises: the bottom of the package, importing nothing of
jaxwalk's (so that the lowest layer, :mod:`jaxwalk.store`, can raise it too)."""


class ConfigError(ValueError):
    """A bad config: the message is one line that names the field."""
