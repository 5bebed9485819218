//! Compiles the one-function C++ shim over manifold3d's global parameters (cpp/).
fn main() {
    println!("cargo:rerun-if-changed=cpp/manifold_params.cpp");
    cc::Build::new().cpp(true).std("c++17").file("cpp/manifold_params.cpp").compile("hairtool_manifold_params");
}
