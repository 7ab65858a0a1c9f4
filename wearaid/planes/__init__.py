"""The planar step detector of Pradeep, Medioni and Weiland (2008), made fast."""
