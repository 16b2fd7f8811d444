//! `rbms`: the command line over the built-in domains.

fn main() {
    // A closed pipe (`rbms ... | head -1`) ends the process quietly, as for
    // any Unix tool, instead of a panic in `println!`.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any
    // thread starts; no handler runs Rust code.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let registry = rbms_core::domains::registry::Registry::builtin();
    std::process::exit(rbms::main_with(&registry));
}
