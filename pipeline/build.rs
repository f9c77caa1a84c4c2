// Embedding Python: link against the interpreter pyo3 resolved and record its library
// directory as an rpath, so the binary loads that libpython and not the system one.
fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
}
