"""The SA-203 flight simulator: truth (earth, vehicle, sensors) and the LVDC flight program."""
