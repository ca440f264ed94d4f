"""Experiments: runnable studies that combine the library's pieces and write run folders."""
