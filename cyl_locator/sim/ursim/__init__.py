"""cyl-ursim: a Universal Robots controller simulator that the unmodified ur_rtde client talks to."""
