"""Robot models built from published descriptions (chapter 5-6: the iCub)."""
