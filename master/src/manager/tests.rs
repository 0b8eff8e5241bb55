//! Unit tests of the job manager (no network).
