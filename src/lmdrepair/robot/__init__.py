"""Stage 4: robot program generation and verification."""
