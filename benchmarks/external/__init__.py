"""The external battery: systems rbms did not write (Gymnasium's classic
control and MuJoCo) as the truth, each with a model class that contains
it and model classes that are wrong the way engineers get them wrong.
Written against rbms's public Python API only. See README.md."""
