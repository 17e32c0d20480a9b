"""Pictures of the motion itself (issue 17): angle curves over a scene's frames with their keys,
limits and sources (`marionette plot`), and joint deviation over time (`diff --motion --plot`).
Drawn with matplotlib's Agg renderer; docs/plot.md."""
