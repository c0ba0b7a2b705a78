"""Helpers every other sub-package uses: JSON I/O (:mod:`.jsonio`) and geometry (:mod:`.geometry`)."""
