"""The ground control station in the browser (``fwflock gcs``): a person flies the leader, the squad follows."""
