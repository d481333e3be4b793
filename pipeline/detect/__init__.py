"""Detection front-end: blur + Otsu, near-field, PaTS, DBSCAN, occlusion, boundary, consolidation."""
