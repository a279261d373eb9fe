"""Instructions generated from a path and its scene, shaped after R2R's.

A path is cut into legs where it turns (a heading change over 30°). An instruction says how to set off
(turn left / right / around), then, leg by leg, the turn, the room left or entered (through a doorway
or an open-plan opening) and at most one landmark passed (on which side), and where to stop ("stop next
to the small red ottoman"), keeping R2R's length (about 26 words) by dropping the least informative
clauses first. Landmarks are named by category (or a synonym) with attributes drawn from what the
scene holds: the object's colour and material, its size against its category's, round shapes, and where
it stands in its room (a corner, the middle, against a wall); rooms by type (or a synonym), sometimes by
their walls' colour or their floor. Every clause has many templates, verbs and spatial relations, and
each instruction of a path draws its own, so wording varies as between R2R's three annotators.
:meth:`InstructionGenerator.describe_with_mentions` returns, with the text, what every landmark phrase
refers to, so a test can check each is where the instruction says.

:mod:`.phrases` holds the words and phrase tables, :mod:`.landmarks` what a scene offers to name (its
landmarks, their attributes and their distances to the path), :mod:`.generator` the
:class:`~trajwp.data.instructions.generator.InstructionGenerator` that assembles the text.
"""

from trajwp.data.instructions.generator import InstructionGenerator
from trajwp.data.instructions.landmarks import Mention
from trajwp.data.instructions.phrases import INSTRUCTIONS_VERSION

__all__ = ["INSTRUCTIONS_VERSION", "InstructionGenerator", "Mention"]
