"""The fish: parameters, the symbolic model (1)-(16), desired paths, tail laws, the servo's spline."""
