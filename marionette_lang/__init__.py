"""marionette_lang: a declarative language for animating articulated figures."""

__version__ = "0.1.0"
LANGUAGE_VERSIONS = (1,)
