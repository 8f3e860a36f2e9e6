"""Teleoperation: record demonstrations by hand, or drive one agent beside trained policies.

* :mod:`mimicd.teleop.devices`: robosuite's keyboard (held keys move) and SpaceMouse, read as
  one :class:`~mimicd.teleop.devices.Command` per step; the session keys.
* :mod:`mimicd.teleop.drivers`: a command -> the driven agent's action (planar waypoints; the
  arms' target poses, one arm at a time or both following the pot's frame).
* :mod:`mimicd.teleop.session`: the record / save / discard loop, through
  :class:`~mimicd.data.MultiAgentDatasetWriter` (crash-safe, resumable).
* :mod:`mimicd.teleop.views`: the planar tasks' live plot.

``recipes/teleop.py`` puts them together; README "Teleoperated demonstrations" has the key map.
"""
