//! Tests of the whole geometry stage through the public contract (build → bound/decide/split/dice).
