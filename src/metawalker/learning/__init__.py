"""The learning controller: tile coding, Watkins Q(lambda), trainers, learning runs, policy files."""
