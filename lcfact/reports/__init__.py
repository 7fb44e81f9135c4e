"""Reports: typed results, JSON documents, statistics, tables and plots (ARCHITECTURE.md)."""
