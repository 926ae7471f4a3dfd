"""Tools of the kneed walker stack that belong to no single node."""
