"""The web dashboard: live mission view on offline map tiles (issue 20)."""
