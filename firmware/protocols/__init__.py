"""Protocols of the devices the firmware talks to, one DBC and its exact quantisation each."""
