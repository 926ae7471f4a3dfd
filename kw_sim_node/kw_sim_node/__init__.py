"""The kneed passive dynamic walker: model library (walker), analysis CLI and the simulation node."""
