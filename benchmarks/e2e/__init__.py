"""The end-to-end benchmark (``python -m benchmarks.e2e.run_e2e``) and its look-ahead what-if (README.md)."""
