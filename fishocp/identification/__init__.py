"""The fish's parameters identified from a camera track."""
