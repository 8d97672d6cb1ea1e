"""The perceptual study's statistics: ratings export (docs/export.md) in, report out (docs/analysis.md)."""
