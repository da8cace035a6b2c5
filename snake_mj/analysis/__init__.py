"""Layer 3, analysis: numbers from records: tracking metrics (``metrics``), the comparison of
two plants (``compare``), the regression harness (``regress``) and the identification of the
simplified model from open-loop experiments (``calibration``). Reads records; may run
simulations (regress, calibration), never draws."""
