"""Physics family: five VMAS-style contextual tasks on the pymunk 2D physics engine."""
