"""The bundled configs of jaxwalk (TOML files beside this one)."""
