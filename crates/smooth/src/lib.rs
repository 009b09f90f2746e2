//! Savitzky–Golay and other motion filters.
