"""Thin viser bindings: build widgets, forward callbacks to the model, refresh from it."""
