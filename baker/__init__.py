"""baker: two-bounce diffuse lightmaps for glTF assets."""
