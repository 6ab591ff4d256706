"""The version of gridnav (one place: the package, file metadata and manifests read it)."""

__version__ = "0.1.0"
