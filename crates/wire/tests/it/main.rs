//! pcs-wire's integration tests, one binary (one link) for all; each file
//! here is a module. proptest keeps its regressions in
//! `tests/proptest-regressions/<module>.txt`, beside this folder.

mod documented_rules;
mod mass_fuzz;
mod never_panics;
