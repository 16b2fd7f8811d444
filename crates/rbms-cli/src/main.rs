//! `rbms`: the command line over the built-in domains.

fn main() {
    let registry = rbms_core::domains::registry::Registry::builtin();
    std::process::exit(rbms::main_with(&registry));
}
