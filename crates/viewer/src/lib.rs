//! The egui stick-figure previewer.
