"""The paper harness behind ``khsim paper``: the IPSO-IGSA paper's experiments as seeded
jobs (``experiments``), their measures (``metrics``), and the report set beside the
paper's published numbers (``summary``, ``report``, ``figures``, ``published``)."""
