"""Rig: the character as data (RigSpec), building it from bones, reading armatures, bone names, default rig files."""
