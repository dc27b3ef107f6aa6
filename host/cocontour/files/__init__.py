"""Files a user brings or gets: the cell file, contour files (CSV, DXF, SVG),
plan and run files, all written atomically."""
