"""CLI commands, one module each (see ``romo_blender.cli``)."""
