"""Helpers shared by every stage: small linear algebra, chunked maps, compilation, caching, atomic files."""
