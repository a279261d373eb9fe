"""Pictures: top-down maps, panoramas."""
