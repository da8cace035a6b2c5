"""Layer 5, studies: whole jobs built from the layers below: one run with its files
(``run``), the two-plant transfer (``transfer``), the open-loop gait (``gait``) and the
paper's figures (``paper_figures``). The CLI is a thin shell over these."""
