"""Design stages: identification, the shaping filter (problem 13), the structured PID (problem 9
and the worst-case time-domain design), the H-infinity baseline, verification over the family,
implementation and export for the board, and closed-loop validation on the nonlinear actuator.
Each stage is a function with typed inputs returning a result dataclass."""
