"""Watching runs in Rerun: the live viewer, the conversion of messages, the one module that calls Rerun."""
