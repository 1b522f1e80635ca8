"""Robots: DH tables to MJCF, built-in arms, and user MJCF files.

Site naming of DH robots: ``link1_end`` ... ``linkN_end`` at the end of every
link (DH frame ``i``), plus ``tool`` where a tool transform is given.
"""

from kmfjax.sim.robots.dh import DHRow, fk, mjcf_from_dh, parse_angle, parse_table
from kmfjax.sim.robots.registry import builtin_names, builtin_spec, conf_dir, make, snake_table
from kmfjax.sim.robots.robot import Robot, from_xml, load

__all__ = [
    "Robot",
    "DHRow",
    "make",
    "load",
    "from_xml",
    "builtin_names",
    "builtin_spec",
    "conf_dir",
    "mjcf_from_dh",
    "parse_table",
    "parse_angle",
    "fk",
    "snake_table",
]
