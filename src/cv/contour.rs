//! Contours (in progress: owned by the fusion work).
