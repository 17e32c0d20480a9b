"""USD output (SPEC section 6): animated UsdSkel written through the bulk Sdf API."""
