"""Layer 1, control: the paper's controller (``paper``) and its laws: gait (10), guidance
(14)-(17), speed (24)-(35), formation (51), reference filters, one kernel each, applied over
robots by ``laws.per_robot``; the ``Controller`` protocol a user's controller implements
(``base``). Sees only the reduced state; knows nothing of MuJoCo."""
