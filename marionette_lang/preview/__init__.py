"""Seeing the marionette: a PyVista scene view shared by `render` and `preview`."""
