"""Tables and folders: CSV files, servo file formats, atomic result folders."""
