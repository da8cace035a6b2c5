"""The MuJoCo full-dynamics plant (under construction)."""
