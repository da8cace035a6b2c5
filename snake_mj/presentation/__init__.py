"""Layer 4, presentation: what people look at, drawn from records: figures, the rerun
recording (``rrd``), offscreen video (``video``) and the progress bar."""
