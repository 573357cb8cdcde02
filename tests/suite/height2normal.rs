//! height2normal: stencils, signs, conventions, analytic accuracy, tiling, determinism, CLI.
