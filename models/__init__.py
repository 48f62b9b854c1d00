"""Shipped trained models and their manifest (package data).

Located through ``armreflex.common.files.models_dir``.
"""
