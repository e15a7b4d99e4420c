//! Gridded terrain (placeholder).
