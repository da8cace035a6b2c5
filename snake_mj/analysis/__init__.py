"""Layer 3, analysis: numbers from records: tracking metrics (``metrics``), the comparison of
two plants (``compare``) and the regression harness (``regress``). Reads records; may run
simulations (regress), never draws."""
