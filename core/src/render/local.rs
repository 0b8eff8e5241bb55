//! `reyes render`'s transport: worker threads in one process driving the shared scheduler.
