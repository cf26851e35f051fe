"""Code shared by two or more services: bus, session flags, service lifecycle, loops, maths."""
