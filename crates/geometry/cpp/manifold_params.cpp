// One switch of manifold3d's global execution parameters, which the manifold-rs bindings do
// not expose: `ExecutionParams::cleanupTriangles` (see src/boolean.rs for why it is off).
//
// The struct is declared here as manifold3d 3.0 declares it in include/manifold/common.h
// (vendored by manifold-rs =0.7.0, pinned in Cargo.toml): five bools, in this order. The
// function is manifold3d's own `manifold::ManifoldParams()`, linked from manifold-rs.
namespace manifold {
struct ExecutionParams {
  bool intermediateChecks;
  bool verbose;
  bool processOverlaps;
  bool suppressErrors;
  bool cleanupTriangles;
};
ExecutionParams& ManifoldParams();
}  // namespace manifold

static_assert(sizeof(manifold::ExecutionParams) == 5, "manifold3d 3.0 ExecutionParams layout");

extern "C" void hairtool_manifold_set_cleanup_triangles(bool on) {
  manifold::ManifoldParams().cleanupTriangles = on;
}

extern "C" bool hairtool_manifold_cleanup_triangles() {
  return manifold::ManifoldParams().cleanupTriangles;
}
