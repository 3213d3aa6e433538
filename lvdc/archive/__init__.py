"""Archive writers: hive-partitioned Parquet datasets and MCAP files."""
