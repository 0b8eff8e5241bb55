//! Only tests: `tests/browser.rs` drives the master's web page in headless Chromium.
