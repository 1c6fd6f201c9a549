//! pcs-formats' integration tests, one binary (one link) for all; each file
//! here is a module.

mod formats;
mod fuzz;
mod mass_fuzz;
