"""Layer 2, simulation: the closed loop (``runner.simulate``), the record of a run
(``record.RunRecord``) and the signals derived from it (``derived``). Imports core, control
and plants only."""
